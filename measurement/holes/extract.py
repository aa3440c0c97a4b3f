"""Paper 000's edge-enhancement feature algorithm: one subpixel ellipse per hole image.

Stages, in the paper's order (its Fig. 5 and 6 a-h), each acting on the image named:

0. ROI: the search window of the raw frame.
1. grey G.
2. Canny edge map E of G.
3. dynamic binarisation B of G: a local-mean threshold, so shading and highlights across
   the plate do not move the level.
4. regions of B whose area, major axis, eccentricity, solidity and extent lie in range: F0.
5. F0 with its holes filled, then closed: F ("initial features").
6. F eroded: Fe.
7. R1 = E AND NOT Fe: the edge map without the edges inside the hole (burr and defect edges).
8. F dilated: Fd.
9. R2 = R1 AND Fd: the edges in the band Fd \\ Fe about the coarse outline ("features edge").
10. R2 closed: the final outline.

Then (the production additions of the paper's section 8): an ellipse through the outline
pixels places one edge profile per pixel of circumference, refined to a subpixel logistic
edge along the ellipse normal; the points move out by the blur-curvature offset, are
undistorted to ideal pixels (the camera matrix without lens distortion, where a circle's
image is exactly an ellipse) and fitted with a geometric ellipse, rejecting outliers
(burrs, the edges of defects and reflections that reach the band).

E is only ever read inside Fd, so it is computed on each region's window (with Canny
thresholds from that region's own contrast), never on the whole frame: the same map where
it is used, at a fraction of the cost. Stages 5-10 likewise run per region.
"""

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Annotated

import cv2
import numpy as np
from annotated_types import Ge, Interval

from measurement.camera import CameraIntrinsics, undistort_points
from measurement.consistency import correlation_factor
from measurement.edges import LOGISTIC_TO_GAUSS_SIGMA, refine_edge_points
from measurement.errors import DegenerateFit, InvalidInput
from measurement.fitting import (
    EllipseFit,
    fit_circle,
    fit_ellipse,
    fit_ellipse_direct,
    fit_rejecting_outliers,
)
from measurement.images import to_grey

STAGES = ("G", "E", "B", "F0", "F", "Fe", "R1", "Fd", "R2", "outline")
MIN_RIM_POINTS = 24
OUTLIER_SIGMAS = 4.0
# Sobel magnitude of a blurred step of contrast c (blur ~1 px) peaks near 3 c: hysteresis
# thresholds at c and 0.4 c keep the rim and drop the shallow slopes of stains and glare.
CANNY_HIGH, CANNY_LOW = 1.0, 0.4

Range = tuple[Annotated[float, Ge(0)], Annotated[float, Ge(0)]]


@dataclass(frozen=True)
class RegionLimits:
    """Stage 4: the accepted properties of a hole's binarised region, pixels.

    major axis = 4 sqrt(lambda1), eccentricity = sqrt(1 - lambda2 / lambda1) from the
    region's second moments (lambda1 >= lambda2); solidity = contour area / convex-hull area;
    extent = pixel count / bounding-box area (pi / 4 for a disc).
    """

    area_px: Range
    major_axis_px: Range
    max_eccentricity: Annotated[float, Interval(ge=0, le=1)] = 0.8
    min_solidity: Annotated[float, Interval(ge=0, le=1)] = 0.9
    extent: Range = (0.6, 0.95)

    def __post_init__(self) -> None:
        for name in ("area_px", "major_axis_px", "extent"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise InvalidInput(f"region limit {name}: the minimum must be below the maximum")

    @classmethod
    def for_diameters(
        cls, diameters_mm: np.ndarray, focal_px: float, distance_mm: tuple[float, float]
    ) -> "RegionLimits":
        """Limits for holes of the given diameters (mm) seen at ``distance_mm`` (nearest,
        farthest) through a lens of ``focal_px``: the image diameter range with 30 % to spare
        for tilt, binarisation and burrs."""
        d = np.asarray(diameters_mm, dtype=np.float64)
        lo = 0.7 * focal_px * d.min() / distance_mm[1]
        hi = 1.3 * focal_px * d.max() / distance_mm[0]
        return cls(area_px=(0.5 * np.pi / 4 * lo**2, np.pi / 4 * hi**2), major_axis_px=(lo, hi))


@dataclass(frozen=True)
class EdgeEnhancement:
    """Settings of the stages (pixels, and grey levels on the 8-bit scale).

    roi_px: (x, y, width, height) search window, None for the whole frame.
    block_px: window of the local-mean threshold (stage 3), odd; None: 3 x the largest
    accepted major axis. threshold_offset: how far below the local mean a hole pixel lies;
    None: a quarter of the step between the means of the window's two Otsu classes (the
    glare about a highlight dips below the local mean too, but by far less than a hole).
    band_px: erosion and dilation radius (stages 6, 8); None: 6 % of the region's major axis,
    at least 3 px. close_px: closing radius (stages 5, 10). profile_half_length_px: half
    length of the subpixel edge profiles. max_rim_points: profiles per hole at most.
    """

    roi_px: (
        tuple[
            Annotated[int, Ge(0)],
            Annotated[int, Ge(0)],
            Annotated[int, Ge(16)],
            Annotated[int, Ge(16)],
        ]
        | None
    ) = None
    block_px: Annotated[int, Ge(3)] | None = None
    threshold_offset: Annotated[float, Ge(0)] | None = None
    band_px: Annotated[int, Interval(ge=1, le=50)] | None = None
    close_px: Annotated[int, Interval(ge=1, le=20)] = 2
    profile_half_length_px: Annotated[int, Interval(ge=3, le=30)] = 8
    max_rim_points: Annotated[int, Interval(ge=MIN_RIM_POINTS, le=5000)] = 360


@dataclass(frozen=True, eq=False)
class Region:
    """A region that passed stage 4: its window (x, y, w, h) in frame pixels, its mask F0
    in that window (uint8 0/255) and its properties."""

    window: tuple[int, int, int, int]
    mask: np.ndarray
    area_px: float
    major_axis_px: float
    eccentricity: float
    solidity: float
    extent: float


@dataclass(frozen=True, eq=False)
class HoleImage:
    """One hole in one image.

    ellipse: the fit in ideal pixels (undistorted, the camera's own matrix), with its 5 x 5
    covariance; rim_ideal: (N, 2) the inlier rim points it was fitted to, ideal pixels,
    moved out by the blur-curvature offset; rim_px: (N, 2) the same points in the frame's
    pixels (for drawing); rejected: rim points the fit rejected; region: its stage-4 region.
    stages: stage name -> uint8 window image (STAGES), empty unless asked for.
    """

    ellipse: EllipseFit
    rim_ideal: np.ndarray
    rim_px: np.ndarray
    rejected: int
    region: Region
    stages: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class Extraction:
    """Holes found in a frame, and why the other candidate regions were dropped."""

    holes: tuple[HoleImage, ...]
    dropped: tuple[str, ...]


def grey_frames(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frame as (grey for subpixel sampling, 8-bit grey for the binary stages).

    An 8-bit grey frame is used as it is (no full-frame copy); others go through to_grey
    and are stretched to 8 bits for stages 2-10.
    """
    if pixels.ndim == 2 and pixels.dtype == np.uint8:
        return pixels, pixels
    grey = to_grey(pixels)
    return grey, cv2.normalize(grey, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def roi_window(shape: tuple[int, int], settings: EdgeEnhancement) -> tuple[int, int, int, int]:
    """Stage 0: the search window (x, y, w, h) inside a frame of ``shape`` (H, W)."""
    h, w = shape
    if settings.roi_px is None:
        return 0, 0, w, h
    x, y, rw, rh = settings.roi_px
    if x + 16 > w or y + 16 > h:
        raise InvalidInput(f"roi_px {settings.roi_px} lies outside the {w}x{h} frame")
    return x, y, min(rw, w - x), min(rh, h - y)


@dataclass(frozen=True, eq=False)
class Binarised:
    """Stage 3 on the search window decimated by ``factor`` (area averaging, which also
    averages the noise down so that the threshold's fringes leave fewer specks to label):
    binary (h, w) uint8, 255 where darker than the local mean by more than ``offset`` grey
    levels; mean (h, w) float32, that local mean."""

    factor: int
    binary: np.ndarray
    mean: np.ndarray
    offset: float

    def window(self, g8: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
        """The binary image of stage 3 at full resolution in a window (x, y, w, h) of the
        search window, from its 8-bit grey there (h, w) and the local mean upsampled."""
        x, y, w, h = window
        s = self.factor
        dx0, dy0 = x // s, y // s
        dx1, dy1 = -(-(x + w) // s), -(-(y + h) // s)
        mean = cv2.resize(
            self.mean[dy0:dy1, dx0:dx1],
            ((dx1 - dx0) * s, (dy1 - dy0) * s),
            interpolation=cv2.INTER_LINEAR,
        )[y - dy0 * s : y - dy0 * s + h, x - dx0 * s : x - dx0 * s + w]
        return np.where(g8 < mean - self.offset, 255, 0).astype(np.uint8)


def binarise(g8: np.ndarray, limits: RegionLimits, settings: EdgeEnhancement) -> Binarised:
    """Stage 3: pixels darker than their neighbourhood's mean by threshold_offset."""
    # decimate while the smallest accepted hole keeps 16 px across
    factor = max(1, int(limits.major_axis_px[0] // 16))
    small = (
        cv2.resize(g8, (g8.shape[1] // factor, g8.shape[0] // factor), interpolation=cv2.INTER_AREA)
        if factor > 1
        else g8
    )
    block = (settings.block_px or int(3 * limits.major_axis_px[1])) // factor
    block = max(3, min(block, 2 * (min(small.shape) // 2) - 1)) | 1
    offset = settings.threshold_offset
    if offset is None:
        hist = cv2.calcHist([small], [0], None, [256], [0, 256]).ravel()
        level, _ = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        grey = np.arange(256)
        dark, light = grey <= level, grey > level
        step = (hist[light] @ grey[light]) / max(hist[light].sum(), 1) - (
            hist[dark] @ grey[dark]
        ) / max(hist[dark].sum(), 1)
        offset = 0.25 * step
    mean = cv2.boxFilter(
        small.astype(np.float32), -1, (block, block), borderType=cv2.BORDER_REPLICATE
    )
    binary = np.where(small < mean - offset, 255, 0).astype(np.uint8)
    return Binarised(factor, binary, mean, float(offset))


def _properties(mask: np.ndarray) -> tuple[float, float, float] | None:
    """(major axis, eccentricity, solidity) of a region's mask, or None for a region without
    an outline."""
    m = cv2.moments(mask, binaryImage=True)
    cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
    lam = np.linalg.eigvalsh(cov)[::-1]
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outline = max(contours, key=cv2.contourArea)
    hull_area = cv2.contourArea(cv2.convexHull(outline))
    if hull_area <= 0 or lam[0] <= 0:
        return None
    return (
        4.0 * np.sqrt(lam[0]),
        float(np.sqrt(max(1.0 - lam[1] / lam[0], 0.0))),
        cv2.contourArea(outline) / hull_area,
    )


def candidate_regions(
    g8: np.ndarray, binarised: Binarised, limits: RegionLimits, margin: int
) -> tuple[list[Region], list[str]]:
    """Stage 4: connected regions of the binary image within the limits and not touching
    the search window's border (properties from the decimated image, in full-resolution
    pixels), each with its full-resolution mask in its window grown by ``margin`` px.
    Returns the regions (windows in the search window's pixels) and why others were dropped
    (only those of roughly hole size, to keep the report short)."""
    s = binarised.factor
    _, labels, stats, _ = cv2.connectedComponentsWithStats(binarised.binary, connectivity=8)
    h, w = binarised.binary.shape
    kept, dropped = [], []
    area = stats[:, cv2.CC_STAT_AREA] * s * s
    # label 0 is the background; specks of noise are most labels, so filter them in bulk
    sized = np.flatnonzero((area >= limits.area_px[0]) & (area <= limits.area_px[1]))
    for k in sized[sized > 0]:
        x, y, bw, bh, n = (int(v) for v in stats[k])
        where = f"region at ({s * (x + bw / 2):.0f}, {s * (y + bh / 2):.0f}) px"
        if x == 0 or y == 0 or x + bw == w or y + bh == h:
            dropped.append(f"{where} touches the search window's border")
            continue
        small = (labels[y : y + bh, x : x + bw] == k).astype(np.uint8) * 255
        props = _properties(small)
        if props is None:
            continue
        major, ecc, solidity = s * props[0], props[1], props[2]
        extent = n / (bw * bh)
        checks = (
            (
                limits.major_axis_px[0] <= major <= limits.major_axis_px[1],
                f"major axis {major:.1f}",
            ),
            (ecc <= limits.max_eccentricity, f"eccentricity {ecc:.2f}"),
            (solidity >= limits.min_solidity, f"solidity {solidity:.2f}"),
            (limits.extent[0] <= extent <= limits.extent[1], f"extent {extent:.2f}"),
        )
        failed = [why for ok, why in checks if not ok]
        if failed:
            dropped.append(f"{where}: {', '.join(failed)} out of range")
            continue
        x0, y0 = max(s * x - margin, 0), max(s * y - margin, 0)
        x1 = min(s * (x + bw) + margin, g8.shape[1])
        y1 = min(s * (y + bh) + margin, g8.shape[0])
        window = (x0, y0, x1 - x0, y1 - y0)
        mask = _full_resolution_region(g8[y0:y1, x0:x1], binarised, window, small, (s * x, s * y))
        kept.append(Region(window, mask, float(area[k]), major, ecc, solidity, extent))
    return kept, dropped


def _full_resolution_region(
    g8: np.ndarray,
    binarised: Binarised,
    window: tuple[int, int, int, int],
    small: np.ndarray,
    corner: tuple[int, int],
) -> np.ndarray:
    """F0 at full resolution in ``window``: of the full-resolution binary regions there, the
    one overlapping most the decimated region ``small`` (whose top-left pixel is at
    ``corner``, full-resolution pixels of the search window)."""
    binary = binarised.window(g8, window)
    _, labels = cv2.connectedComponents(binary, connectivity=8)
    s = binarised.factor
    up = np.kron(small > 0, np.ones((s, s), dtype=bool))
    ox, oy = corner[0] - window[0], corner[1] - window[1]
    under = labels[oy : oy + up.shape[0], ox : ox + up.shape[1]][
        up[: labels.shape[0] - oy, : labels.shape[1] - ox]
    ]
    votes = np.bincount(under[under > 0])
    if votes.size == 0:
        return np.zeros_like(binary)
    return np.where(labels == np.argmax(votes), 255, 0).astype(np.uint8)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """A region mask (uint8 0/255) with its enclosed holes filled."""
    padded = cv2.copyMakeBorder(mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    outside = padded.copy()
    cv2.floodFill(outside, None, (0, 0), 255)
    return mask | cv2.bitwise_not(outside)[1:-1, 1:-1]


def enhanced_outline(
    g8: np.ndarray, binary: np.ndarray, region: Region, settings: EdgeEnhancement
) -> dict[str, np.ndarray]:
    """Stages 2 and 5-10 in one region's window, from the frame's 8-bit grey and the
    window of stage 3's binary image: the stage images by name (uint8 0/255, G the grey
    window); "outline" is the final feature outline."""
    x, y, w, h = region.window
    G = g8[y : y + h, x : x + w]
    band = settings.band_px or max(3, round(0.06 * region.major_axis_px))
    F = cv2.morphologyEx(fill_holes(region.mask), cv2.MORPH_CLOSE, _disc(settings.close_px))
    Fe = cv2.erode(F, _disc(band))
    Fd = cv2.dilate(F, _disc(band))
    ring = Fd > Fe
    # the region's own contrast: the band's outer half against the eroded core
    contrast = float(np.mean(G[ring & (F == 0)])) - float(np.mean(G[Fe > 0]))
    E = cv2.Canny(G, CANNY_LOW * contrast, CANNY_HIGH * contrast, L2gradient=True)
    R1 = cv2.bitwise_and(E, cv2.bitwise_not(Fe))
    R2 = cv2.bitwise_and(R1, Fd)
    outline = cv2.morphologyEx(R2, cv2.MORPH_CLOSE, _disc(settings.close_px))
    return {
        "G": G,
        "E": E,
        "B": binary,
        "F0": region.mask,
        "F": F,
        "Fe": Fe,
        "R1": R1,
        "Fd": Fd,
        "R2": R2,
        "outline": outline,
    }


def _ellipse_or_circle(points: np.ndarray) -> EllipseFit:
    """fit_ellipse, or for a rim too round for the ellipse's angle to be determined, the
    circle fit as an ellipse with a = b (its angle's covariance NaN)."""
    try:
        return fit_ellipse(points)
    except DegenerateFit:
        c = fit_circle(points)
        cov = np.full((5, 5), np.nan)
        cov[:3, :3] = c.covariance
        cov[3, :3] = cov[:3, 3] = c.covariance[2]
        cov[3, 3] = c.covariance[2, 2]
        return EllipseFit(c.centre, c.radius, c.radius, 0.0, cov, c.residuals)


@dataclass(frozen=True, eq=False)
class _Rim:
    """A hole's coarse ellipse (centre (2,), semi-axes a, b) from its outline pixels, and
    its edge-profile starts (K, 2) px with their outward normals (K, 2)."""

    centre: np.ndarray
    a: float
    b: float
    starts: np.ndarray
    normals: np.ndarray


def coarse_rim(
    outline: np.ndarray, window: tuple[int, int, int, int], settings: EdgeEnhancement
) -> _Rim:
    """The direct ellipse through a final outline's pixels (window image, uint8) and one
    profile start per angular bin about it: the outline pixel nearest the ellipse."""
    ys, xs = np.nonzero(outline)
    if len(xs) < MIN_RIM_POINTS:
        raise DegenerateFit(f"the outline keeps {len(xs)} edge pixels, too few for a rim")
    px = np.column_stack([xs + window[0], ys + window[1]]).astype(np.float64)
    (cx, cy), (d1, d2), angle = cv2.fitEllipseDirect(px.astype(np.float32))
    if not (np.isfinite([cx, cy, d1, d2]).all() and min(d1, d2) > 4):
        raise DegenerateFit("the outline pixels do not form an ellipse")
    a, b = d1 / 2, d2 / 2
    rot = np.deg2rad(angle)
    U = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    M = U @ np.diag([1 / a**2, 1 / b**2]) @ U.T
    centre = np.array([cx, cy])
    n_bins = int(np.clip(2 * np.pi * np.sqrt(a * b), MIN_RIM_POINTS, settings.max_rim_points))
    d = px - centre
    theta = np.arctan2(d[:, 1], d[:, 0])
    bins = np.floor((theta + np.pi) / (2 * np.pi) * n_bins).astype(np.intp) % n_bins
    off = np.abs(np.sqrt(np.einsum("ni,ij,nj->n", d, M, d)) - 1.0)
    order = np.lexsort((off, bins))
    _, first = np.unique(bins[order], return_index=True)
    pick = order[first]
    normals = d[pick] @ M  # half the quadric's gradient: outward, dark hole to bright plate
    return _Rim(centre, a, b, px[pick], normals / np.linalg.norm(normals, axis=1, keepdims=True))


def fit_rim(rim_ideal: np.ndarray) -> tuple[EllipseFit, np.ndarray]:
    """Robust ellipse through rim points (N, 2) in order around the rim: outliers (burrs,
    stains) are rejected against direct (algebraic) fits, whose Sampson distances cost no
    iterations, then the geometric fit is made on the inliers once, its covariance scaled
    for residuals correlated around the rim. Returns it and the inlier mask (N,)."""
    _, inliers = fit_rejecting_outliers(
        rim_ideal, fit_ellipse_direct, lambda c, p: c.distances(p), sigmas=OUTLIER_SIGMAS
    )
    if inliers.sum() < MIN_RIM_POINTS:
        raise DegenerateFit(f"only {int(inliers.sum())} rim points agree on one ellipse")
    fit = _ellipse_or_circle(rim_ideal[inliers])
    return replace(fit, covariance=fit.covariance * correlation_factor(fit.residuals)), inliers


def ideal_pixels(points_px: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Frame pixels (N, 2) -> ideal pixels (N, 2): undistorted, through the camera matrix."""
    K = camera.camera_matrix
    return undistort_points(points_px, camera) @ K[:2, :2].T + K[:2, 2]


def subpixel_holes(
    grey: np.ndarray, rims: list[_Rim], camera: CameraIntrinsics, settings: EdgeEnhancement
) -> list[tuple[EllipseFit, np.ndarray, np.ndarray, int] | str]:
    """Each coarse rim refined to subpixel edges and fitted: (ellipse in ideal pixels, inlier
    rim points in ideal and in frame pixels, rejected count), or why it failed.

    All rims go through one edge-profile fit (one batch costs far less than many small
    ones; rims of one frame have like contrasts, which the validity test compares).
    """
    if not rims:
        return []
    half = int(min(settings.profile_half_length_px, *(np.floor(0.4 * r.b) for r in rims)))
    half = max(half, 3)
    edge = refine_edge_points(
        grey, np.vstack([r.starts for r in rims]), np.vstack([r.normals for r in rims]), half
    )
    ends = np.cumsum([len(r.starts) for r in rims])
    out: list[tuple[EllipseFit, np.ndarray, np.ndarray, int] | str] = []
    for rim, sl in zip(rims, np.split(np.arange(ends[-1]), ends[:-1]), strict=True):
        ok = sl[edge.valid[sl]]
        if len(ok) < MIN_RIM_POINTS:
            out.append(
                f"only {len(ok)} of {len(sl)} rim profiles show a clean edge (out of focus, "
                "or glare on the rim?)"
            )
            continue
        # a blurred disc's half-level contour lies sigma^2 / (2 r) inside its edge
        sigma = edge.width[ok] * LOGISTIC_TO_GAUSS_SIGMA
        shift = sigma**2 / (2 * np.sqrt(rim.a * rim.b))
        points = edge.points[ok] + edge_normals(edge.points[ok], rim) * shift[:, None]
        ideal = ideal_pixels(points, camera)
        try:
            fit, inliers = fit_rim(ideal)
        except DegenerateFit as exc:
            out.append(str(exc))
            continue
        out.append((fit, ideal[inliers], points[inliers], int((~inliers).sum())))
    return out


def edge_normals(points: np.ndarray, rim: _Rim) -> np.ndarray:
    """Unit outward directions (N, 2) from a rim's coarse centre to points (N, 2)."""
    d = points - rim.centre
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def extract_holes(
    pixels: np.ndarray,
    camera: CameraIntrinsics,
    limits: RegionLimits,
    settings: EdgeEnhancement,
    keep_stages: bool = False,
) -> Extraction:
    """Every hole the edge-enhancement algorithm finds in a frame (H, W) or (H, W, 3), with
    its ellipse in ideal pixels of ``camera``; keep_stages keeps each hole's stage windows."""
    if pixels.shape[:2] != (camera.height, camera.width):
        raise InvalidInput(
            f"a {pixels.shape[1]}x{pixels.shape[0]} frame for a camera calibrated at "
            f"{camera.width}x{camera.height}"
        )
    grey, g8 = grey_frames(pixels)
    x0, y0, w, h = roi_window(g8.shape, settings)
    roi = g8[y0 : y0 + h, x0 : x0 + w]
    binarised = binarise(roi, limits, settings)
    band_max = settings.band_px or max(3, round(0.06 * limits.major_axis_px[1]))
    margin = band_max + settings.profile_half_length_px + 2
    found, dropped = candidate_regions(roi, binarised, limits, margin)
    regions, rims, stage_sets = [], [], []
    for r in found:
        wx, wy, ww, wh = r.window
        region = Region((wx + x0, wy + y0, ww, wh), *_region_fields(r))
        binary = (
            binarised.window(roi[wy : wy + wh, wx : wx + ww], r.window) if keep_stages else r.mask
        )
        stages = enhanced_outline(g8, binary, region, settings)
        try:
            rims.append(coarse_rim(stages["outline"], region.window, settings))
        except DegenerateFit as exc:
            dropped.append(f"{_where(region)}: {exc}")
            continue
        regions.append(region)
        stage_sets.append(stages if keep_stages else {})
    holes = []
    for region, stages, result in zip(
        regions, stage_sets, subpixel_holes(grey, rims, camera, settings), strict=True
    ):
        if isinstance(result, str):
            dropped.append(f"{_where(region)}: {result}")
            continue
        holes.append(HoleImage(*result, region, stages))
    return Extraction(tuple(holes), tuple(dropped))


def _region_fields(r: Region) -> tuple[np.ndarray, float, float, float, float, float]:
    return r.mask, r.area_px, r.major_axis_px, r.eccentricity, r.solidity, r.extent


def _where(region: Region) -> str:
    x, y, w, h = region.window
    return f"region at ({x + w / 2:.0f}, {y + h / 2:.0f}) px"


def stage_montage(holes: tuple[HoleImage, ...], size: int = 160) -> np.ndarray:
    """The stage windows of each hole side by side (one row per hole, STAGES across), each
    resized to size x size, as a BGR image for people debugging a recipe."""
    rows = []
    for hole in holes:
        if not hole.stages:
            continue
        tiles = [
            cv2.resize(hole.stages[name], (size, size), interpolation=cv2.INTER_AREA)
            for name in STAGES
        ]
        rows.append(np.hstack([np.pad(t, 2, constant_values=128) for t in tiles]))
    if not rows:
        raise InvalidInput("no hole kept its stage images")
    grid = cv2.cvtColor(np.vstack(rows), cv2.COLOR_GRAY2BGR)
    for k, name in enumerate(STAGES):
        cv2.putText(
            grid,
            name,
            (k * (size + 4) + 6, 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 200, 255),
            1,
            cv2.LINE_AA,
        )
    return grid
