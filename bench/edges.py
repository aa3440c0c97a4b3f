"""Subpixel edges and edge normals against exact truth, the Cramer-Rao bound and baselines.

Images are rendered in the pixel frame (OpenCV convention: pixel (i, j) covers [j - 0.5,
j + 0.5] x [i - 0.5, i + 0.5]) from a signed distance to the shape's boundary: coverage on a
supersampled grid, Gaussian blur there, box integration over each pixel, Gaussian noise and
rounding to 8 bit, as in the accuracy notes.
"""

import os
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np
from scipy.special import erf

from measurement.edges import fit_edge_profiles, refine_edge_points, sample_profiles
from measurement.fitting import fit_circle
from measurement.orientation import contour_angles, contour_normals, smooth_angles

SignedDistance = Callable[[np.ndarray, np.ndarray], np.ndarray]

DARK, CONTRAST, NOISE, BLUR = 50.0, 150.0, 2.0, 1.0
HALF_LENGTH = 8  # 17-sample profiles
EDGE_CRB_17 = 0.0293  # px: 17-sample profile, contrast 150, noise 2, blur 1 (accuracy notes)
PAPER_MS_PER_1000 = 145.7  # paper 001, Table 3: 1000 refined edge points, C++ on an i5-8300H


def render(
    shape: tuple[int, int],
    inside: SignedDistance,
    rng: np.random.Generator,
    blur: float = BLUR,
    noise: float = NOISE,
    supersample: int = 8,
) -> np.ndarray:
    """An (H, W) uint8 image: grey DARK where ``inside(x, y)`` (signed distance to the
    boundary in px, positive inside) is positive, DARK + CONTRAST outside.

    Each fine sample's coverage comes from its signed distance, so the grid's staircase
    leaves no bias for a boundary straighter than a fine sample.
    """
    h, w = shape
    fine_x = (np.arange(w * supersample) + 0.5) / supersample - 0.5
    fine_y = (np.arange(h * supersample) + 0.5) / supersample - 0.5
    cover = np.clip(0.5 + inside(*np.meshgrid(fine_x, fine_y)) * supersample, 0.0, 1.0)
    fine = DARK + CONTRAST * (1.0 - cover)
    if blur > 0:
        fine = cv2.GaussianBlur(fine, (0, 0), blur * supersample, borderType=cv2.BORDER_REPLICATE)
    img = fine.reshape(h, supersample, w, supersample).mean(axis=(1, 3))
    return np.clip(np.rint(img + rng.normal(0.0, noise, img.shape)), 0, 255).astype(np.uint8)


def disk(cx: float, cy: float, radius: float) -> SignedDistance:
    """A disk of ``radius`` px centred at (cx, cy) px."""
    return lambda x, y: radius - np.hypot(x - cx, y - cy)


def half_plane(angle: float, distance: float) -> SignedDistance:
    """The half-plane n . p < distance, n = (cos angle, sin angle): its bright side is +n."""
    c, s = np.cos(angle), np.sin(angle)
    return lambda x, y: distance - (c * x + s * y)


def outer_contour(image: np.ndarray) -> np.ndarray:
    """Integer pixels (N, 2) (x, y) along the boundary of the largest dark region (Otsu)."""
    _, mask = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return max(contours, key=len)[:, 0, :]


def open_run(contour: np.ndarray, shape: tuple[int, int], margin: int) -> np.ndarray:
    """The longest stretch (K, 2) of a closed contour that keeps ``margin`` px from the image
    border: a straight edge's own pixels, without the frame the region's contour follows."""
    h, w = shape
    x, y = contour[:, 0], contour[:, 1]
    keep = (x >= margin) & (x < w - margin) & (y >= margin) & (y < h - margin)
    first = np.flatnonzero(keep & ~np.roll(keep, 1))[0]
    keep, contour = np.roll(keep, -first), np.roll(contour, -first, axis=0)
    ends = np.flatnonzero(~keep)
    return contour[: ends[0] if ends.size else len(contour)]


def angle_error_deg(theta: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Wrapped angle differences (N,) in degrees."""
    return np.degrees(np.angle(np.exp(1j * (theta - truth))))


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def parabola_positions(profiles: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Baseline edge positions (M,) px: a 3-point parabola through the peak of each profile's
    central-difference gradient (profiles rising from dark to bright)."""
    g = np.gradient(profiles, axis=1)
    k = np.clip(np.argmax(g, axis=1), 1, len(offsets) - 2)
    rows = np.arange(len(profiles))
    a, b, c = g[rows, k - 1], g[rows, k], g[rows, k + 1]
    return offsets[k] + 0.5 * (a - c) / (a - 2 * b + c) * (offsets[1] - offsets[0])


def snapped_line_points(
    grey: np.ndarray, pixels: np.ndarray, normals: np.ndarray, half_length: int
) -> np.ndarray:
    """Paper 001's sampling-free baseline: edge points (M, 2) px from raw pixels on the line
    of 0, 45, 90 or 135 degrees nearest each normal, moved by s cos(dphi) along the normal."""
    angle = np.arctan2(normals[:, 1], normals[:, 0])
    snapped = np.round(angle / (np.pi / 4)) * (np.pi / 4)
    step = np.rint(np.column_stack([np.cos(snapped), np.sin(snapped)])).astype(np.intp)
    j = np.arange(-half_length, half_length + 1)
    h, w = grey.shape
    cols = np.clip(pixels[:, 0, None] + j * step[:, 0, None], 0, w - 1)
    rows = np.clip(pixels[:, 1, None] + j * step[:, 1, None], 0, h - 1)
    fits = fit_edge_profiles(grey[rows, cols].astype(np.float64), j.astype(np.float64))
    along = fits.position * np.hypot(step[:, 0], step[:, 1]) * np.cos(angle - snapped)
    return pixels + along[:, None] * normals


def straight_edge_trials(
    n_images: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Rendered straight edges at random angles and subpixel offsets: for each image, the
    image, its edge pixels (K, 2) in contour order, the true unit normal (2,) towards the
    bright side and the true line offset (n . p = c) as a 1-element array."""
    trials = []
    size = 96
    for _ in range(n_images):
        angle = rng.uniform(-np.pi, np.pi)
        normal = np.array([np.cos(angle), np.sin(angle)])
        c = normal @ np.full(2, (size - 1) / 2) + rng.uniform(-0.5, 0.5)
        image = render((size, size), half_plane(angle, c), rng)
        run = open_run(outer_contour(image), image.shape, HALF_LENGTH + 4)
        trials.append((image, run, normal, np.array([c])))
    return trials


def synthetic_profiles(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """1-D blurred steps (n, 17) at true positions (n,) in [-0.5, 0.5] px: the CRB's setting."""
    s = np.arange(-HALF_LENGTH, HALF_LENGTH + 1, dtype=float)
    true = rng.uniform(-0.5, 0.5, n)
    sigma = np.sqrt(BLUR**2 + 1 / 12)
    clean = DARK + CONTRAST * 0.5 * (1 + erf((s - true[:, None]) / (np.sqrt(2) * sigma)))
    return clean + rng.normal(0, NOISE, clean.shape), true


def edge_table(quick: bool) -> None:
    """Edge position: the logistic fit against the parabola, on 1-D profiles and images."""
    rng = np.random.default_rng(1)
    s = np.arange(-HALF_LENGTH, HALF_LENGTH + 1, dtype=float)
    y, true = synthetic_profiles(1000 if quick else 4000, rng)
    rows = [
        ("1-D", "logistic edge model, Gauss-Newton", fit_edge_profiles(y, s).position - true),
        ("1-D", "3-point parabola on the gradient", parabola_positions(y, s) - true),
    ]
    logistic, one_pass, parabola, snapped, n_valid, n_all = [], [], [], [], 0, 0
    for image, run, normal, c in straight_edge_trials(10 if quick else 40, rng):
        normals = contour_normals(image, run, closed=False)
        edge = refine_edge_points(image, run, normals, HALF_LENGTH)
        n_valid, n_all = n_valid + edge.valid.sum(), n_all + len(run)
        logistic.append(edge.points[edge.valid] @ normal - c)
        edge = refine_edge_points(image, run, normals, HALF_LENGTH, recentre=False)
        one_pass.append(edge.points[edge.valid] @ normal - c)
        profiles = sample_profiles(image, run.astype(np.float64), normals, s)
        along = parabola_positions(profiles, s)
        parabola.append((run + along[:, None] * normals) @ normal - c)
        snapped.append(snapped_line_points(image, run, normals, HALF_LENGTH) @ normal - c)
    rows += [
        ("image", "logistic, bilinear along the Kroon normal", np.concatenate(logistic)),
        ("image", "  the same, profiles not recentred", np.concatenate(one_pass)),
        ("image", "parabola, bilinear along the Kroon normal", np.concatenate(parabola)),
        ("image", "logistic, raw pixels on the snapped line", np.concatenate(snapped)),
    ]
    print(
        "Edge position, 17-sample profiles (contrast 150, noise 2, blur 1 px): 1-D profiles, "
        f"and rendered straight edges at random angles ({n_all} contour pixels)"
    )
    print(f"{'profiles':8} {'method':44} {'RMS px':>8} {'x CRB':>7} {'mean px':>8}")
    for source, name, err in rows:
        e = err[np.isfinite(err)]
        print(f"{source:8} {name:44} {rms(e):8.4f} {rms(e) / EDGE_CRB_17:7.2f} {e.mean():+8.4f}")
    print(f"{'':8} {'Cramer-Rao bound (17 samples)':44} {EDGE_CRB_17:8.4f}")
    print(
        f"valid refined image points: {n_valid} of {n_all}; image profiles are not "
        "independent 17-sample draws (bilinear samples share pixels), so the 1-D bound is a "
        "reference there, not a limit\n"
    )


def orientation_rows(
    cases: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]],
) -> list[tuple[str, float, float]]:
    """(method, raw RMS deg, filtered RMS deg) over (image, contour pixels, true angle per
    pixel, closed) cases."""
    out = []
    for method in ("kroon", "sobel"):
        raw, smooth = [], []
        for image, px, truth, closed in cases:
            theta = contour_angles(image, px, method)
            raw.append(angle_error_deg(theta, truth))
            smooth.append(angle_error_deg(smooth_angles(theta, px, closed), truth))
        out.append((method, rms(np.concatenate(raw)), rms(np.concatenate(smooth))))
    return out


def circle_cases(
    radius: float, n: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]]:
    """Dark disks of ``radius`` px at subpixel centres: the truth at a contour pixel is the
    radial direction (outwards: dark to bright)."""
    cases = []
    size = int(2 * radius + 4 * HALF_LENGTH)
    for _ in range(n):
        cx, cy = rng.uniform(-0.5, 0.5, 2) + (size - 1) / 2
        image = render((size, size), disk(cx, cy, radius), rng)
        px = outer_contour(image)
        cases.append((image, px, np.arctan2(px[:, 1] - cy, px[:, 0] - cx), True))
    return cases


DISK_CRB_20 = 0.0033  # px per axis: whole disk of radius 20, contrast 150, noise 2, blur 1


def disk_centre_errors(radius: float, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Centre errors (2 n,) px per axis of dark disks at subpixel centres, by method:
    contour pixels refined along their Kroon normals + circle fit, against OpenCV's
    threshold + findContours + fitEllipse."""
    out: dict[str, list[np.ndarray]] = {"edges": [], "opencv": []}
    size = int(2 * radius + 4 * HALF_LENGTH)
    for _ in range(n):
        centre = rng.uniform(-0.5, 0.5, 2) + (size - 1) / 2
        image = render((size, size), disk(*centre, radius), rng)
        px = outer_contour(image)
        edge = refine_edge_points(image, px, contour_normals(image, px))
        out["edges"].append(fit_circle(edge.points[edge.valid]).centre - centre)
        ellipse_centre = cv2.fitEllipse(px.astype(np.float32).reshape(-1, 1, 2))[0]
        out["opencv"].append(np.array(ellipse_centre) - centre)
    return {k: np.concatenate(v) for k, v in out.items()}


def disk_table(quick: bool) -> None:
    errors = disk_centre_errors(20.0, 10 if quick else 60, np.random.default_rng(3))
    print("Disk centre, radius 20 px (contrast 150, noise 2, blur 1 px), per axis")
    print(f"{'method':52} {'RMS px':>8} {'x CRB':>7}")
    for name, key in (
        ("contour pixels, Kroon normals, logistic edges, fit", "edges"),
        ("OpenCV threshold + findContours + fitEllipse", "opencv"),
    ):
        r = rms(errors[key])
        print(f"{name:52} {r:8.4f} {r / DISK_CRB_20:7.2f}")
    print(f"{'Cramer-Rao bound':52} {DISK_CRB_20:8.4f}\n")


def orientation_table(quick: bool) -> None:
    rng = np.random.default_rng(2)
    n = 3 if quick else 12
    sets = [(f"circle, radius {r:.0f} px", circle_cases(r, n, rng)) for r in (10, 20, 40, 80)]
    lines = [
        (image, run, np.full(len(run), np.arctan2(*normal[::-1])), False)
        for image, run, normal, _ in straight_edge_trials(4 * n, rng)
    ]
    sets.append(("straight edges, random angles", lines))
    print(
        "Edge normal angle error, degrees RMS at contour pixels (Otsu + findContours; "
        "contrast 150, noise 2, blur 1 px); filter: zero-phase Butterworth, 20 px cutoff"
    )
    print(f"{'edge':30} {'Kroon raw':>10} {'Sobel raw':>10} {'Kroon filt':>11} {'Sobel filt':>11}")
    for name, cases in sets:
        (_, k_raw, k_f), (_, s_raw, s_f) = orientation_rows(cases)
        print(f"{name:30} {k_raw:10.3f} {s_raw:10.3f} {k_f:11.3f} {s_f:11.3f}")
    print()


def _timed_ms(run: Callable[[], object], repeats: int) -> tuple[float, float]:
    """(median, min) wall time of ``run`` in ms over ``repeats`` calls after a warm-up."""
    run()
    ms = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        ms.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ms), min(ms)


def speed_table(quick: bool) -> None:
    """Normals and refinement of a disk's contour pixels in a 3072 x 2048 8-bit frame (the
    paper's sensor), per 1000 points, pinned to one core."""
    rng = np.random.default_rng(3)
    h, w, radius = 2048, 3072, 700.0
    image = np.full((h, w), DARK + CONTRAST, dtype=np.uint8)
    # only the disk's box is rendered (a whole frame at 8 x 8 supersampling is slow)
    cx, cy = w / 2 + 0.3, h / 2 - 0.2
    x0, y0 = int(cx - radius - 20), int(cy - radius - 20)
    crop = render((2 * int(radius) + 40, 2 * int(radius) + 40), disk(cx - x0, cy - y0, radius), rng)
    image[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]] = crop
    contour = outer_contour(image)
    px, normals = contour[:1000], contour_normals(image, contour)[:1000]
    s = np.arange(-HALF_LENGTH, HALF_LENGTH + 1, dtype=float)
    repeats = 5 if quick else 21
    cases = [
        (
            f"Kroon normals + filter ({len(contour)}-px contour)",
            lambda: contour_normals(image, contour),
            1000 / len(contour),
        ),
        ("sampling (bilinear, 17 per point)", lambda: sample_profiles(image, px, normals, s), 1),
        (
            "refine_edge_points, one pass",
            lambda: refine_edge_points(image, px, normals, HALF_LENGTH, recentre=False),
            1,
        ),
        (
            "refine_edge_points, recentred (default)",
            lambda: refine_edge_points(image, px, normals, HALF_LENGTH),
            1,
        ),
    ]
    cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cpus)})
    try:
        results = [(name, *np.multiply(_timed_ms(run, repeats), k)) for name, run, k in cases]
    finally:
        os.sched_setaffinity(0, cpus)
    print(f"Speed, ms per 1000 edge points on a {w} x {h} uint8 frame, one core ({repeats} runs)")
    print(f"{'stage':46} {'median':>8} {'min':>8} {'/ paper':>8}")
    for name, med, best in results:
        print(f"{name:46} {med:8.2f} {best:8.2f} {med / PAPER_MS_PER_1000:8.3f}")
    print(f"paper 001 (C++, i5-8300H, whole refinement)    {PAPER_MS_PER_1000:8.1f}")


def main(quick: bool) -> None:
    edge_table(quick)
    disk_table(quick)
    orientation_table(quick)
    speed_table(quick)
