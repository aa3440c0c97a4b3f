"""Subpixel edges and edge normals against exact truth (renderer: bench.edges, pixel frame)."""

import numpy as np
import pytest

from bench.edges import (
    DISK_CRB_20,
    EDGE_CRB_17,
    angle_error_deg,
    circle_cases,
    disk_centre_errors,
    parabola_positions,
    rms,
    straight_edge_trials,
    synthetic_profiles,
)
from measurement.edges import (
    LOGISTIC_TO_GAUSS_SIGMA,
    fit_edge_profiles,
    refine_edge_points,
    sample_bilinear,
)
from measurement.errors import InvalidInput
from measurement.fitting import fit_circle
from measurement.orientation import (
    contour_angles,
    contour_normals,
    gradient_at,
    gradient_kroon,
    gradient_sobel,
    smooth_angles,
)

OFFSETS = np.arange(-8, 9, dtype=float)


def test_edge_fit_recovers_a_blurred_step_at_the_noise_limit() -> None:
    """Blur sigma 1 px, contrast 150, noise 2: RMS within 15 % of the 17-sample CRB (0.0293)."""
    y, true = synthetic_profiles(4000, np.random.default_rng(1))
    fits = fit_edge_profiles(y, OFFSETS)
    err = fits.position - true
    assert fits.converged.all()
    assert rms(err) < 1.15 * EDGE_CRB_17, rms(err)
    assert abs(err.mean()) < 0.002
    # the per-profile standard deviation is honest: about the scatter it claims
    assert 0.8 < rms(err) / np.median(fits.position_std) < 1.25
    assert np.median(fits.contrast) == pytest.approx(150, abs=1)


def test_parabola_baseline_is_far_above_the_bound() -> None:
    y, true = synthetic_profiles(4000, np.random.default_rng(2))
    assert rms(parabola_positions(y, OFFSETS) - true) > 1.5 * EDGE_CRB_17


def test_edge_fit_from_a_close_start_reaches_the_same_optimum() -> None:
    y, _ = synthetic_profiles(500, np.random.default_rng(3))
    free = fit_edge_profiles(y, OFFSETS)
    started = fit_edge_profiles(y, OFFSETS, start=(free.position + 0.2, 1.3 * free.width))
    assert started.converged.all()
    assert np.abs(started.position - free.position).max() < 1e-3


def test_profiles_without_an_edge_do_not_converge() -> None:
    rng = np.random.default_rng(4)
    noise = fit_edge_profiles(100 + rng.normal(0, 2, (1000, 17)), OFFSETS)
    assert noise.converged.mean() < 0.05
    flat = fit_edge_profiles(np.full((3, 17), 80.0), OFFSETS)
    assert not flat.converged.any() and np.isinf(flat.position_std).all()


def test_bilinear_samples_of_8_bit_and_float_images_agree() -> None:
    img = np.random.default_rng(5).integers(0, 256, (40, 50)).astype(np.uint8)
    x, y = np.array([0.0, 3.25, 48.9, 60.0]), np.array([0.0, 7.5, 38.2, -3.0])
    expected = [img[0, 0], 0.75 * (0.5 * img[7, 3] + 0.5 * img[8, 3]), 0, img[0, 49]]
    expected[1] += 0.25 * (0.5 * img[7, 4] + 0.5 * img[8, 4])
    fy, fx = 0.2, 0.9  # (48.9, 38.2)
    expected[2] = (1 - fy) * ((1 - fx) * img[38, 48] + fx * img[38, 49]) + fy * (
        (1 - fx) * img[39, 48] + fx * img[39, 49]
    )
    assert np.allclose(sample_bilinear(img, x, y), expected)
    assert np.allclose(sample_bilinear(img.astype(float), x, y), expected)


@pytest.mark.parametrize("gradient", [gradient_kroon, gradient_sobel])
def test_gradients_are_per_pixel_with_the_usual_sign(gradient) -> None:  # type: ignore[no-untyped-def]
    ys, xs = np.mgrid[0:30, 0:40].astype(float)
    gx, gy = gradient(3.0 * xs - 2.0 * ys)
    inner = (slice(3, -3), slice(3, -3))
    assert np.allclose(gx[inner], 3.0) and np.allclose(gy[inner], -2.0)


@pytest.mark.parametrize("method", ["kroon", "sobel"])
def test_gradient_at_pixels_equals_the_gradient_image(method: str) -> None:
    img = np.random.default_rng(6).integers(0, 256, (30, 40)).astype(np.uint8)
    px = np.array([[0, 0], [39, 29], [1, 28], [20, 15]])
    gx, gy = (gradient_kroon if method == "kroon" else gradient_sobel)(img)
    ax, ay = gradient_at(img, px, method)  # type: ignore[arg-type]
    assert np.allclose(ax, gx[px[:, 1], px[:, 0]]) and np.allclose(ay, gy[px[:, 1], px[:, 0]])


def _angle_rms(cases, method: str, smooth: bool) -> float:  # type: ignore[no-untyped-def]
    errs = []
    for image, px, truth, closed in cases:
        theta = contour_angles(image, px, method)  # type: ignore[arg-type]
        errs.append(angle_error_deg(smooth_angles(theta, px, closed) if smooth else theta, truth))
    return rms(np.concatenate(errs))


def test_kroon_normals_beat_sobel_on_a_circle() -> None:
    """Radius 40 px: Kroon ~1.0 deg raw and ~0.15 filtered; Sobel ~1.25 and ~0.55 (its
    direction bias survives the filter)."""
    cases = circle_cases(40.0, 3, np.random.default_rng(7))
    kroon_raw, sobel_raw = _angle_rms(cases, "kroon", False), _angle_rms(cases, "sobel", False)
    kroon, sobel = _angle_rms(cases, "kroon", True), _angle_rms(cases, "sobel", True)
    assert kroon_raw < 0.9 * sobel_raw, (kroon_raw, sobel_raw)
    assert kroon < 0.5 * sobel, (kroon, sobel)
    assert kroon < 0.25, kroon


def test_filtered_normals_follow_a_small_circle_and_straight_edges() -> None:
    rng = np.random.default_rng(8)
    for image, px, truth, _ in circle_cases(15.0, 2, rng):
        normals = contour_normals(image, px)
        err = angle_error_deg(np.arctan2(normals[:, 1], normals[:, 0]), truth)
        assert np.allclose(np.hypot(*normals.T), 1.0)
        assert rms(err) < 0.5 and np.abs(err).max() < 1.5, (rms(err), np.abs(err).max())
    for image, run, normal, _ in straight_edge_trials(4, rng):
        normals = contour_normals(image, run, closed=False)
        err = np.degrees(np.arccos(np.clip(normals @ normal, -1, 1)))
        assert rms(err) < 0.4 and err.max() < 1.5, (rms(err), err.max())


def test_a_closed_contour_has_no_seam_at_its_start() -> None:
    """Starting the same contour elsewhere moves only the arc-length grid's phase (a few
    hundredths of a degree), not the ends (a seam would cost about a degree there)."""
    image, px, _, _ = circle_cases(25.0, 1, np.random.default_rng(9))[0]
    theta = contour_angles(image, px)
    shifted = np.roll(np.arange(len(px)), 40)
    a = smooth_angles(theta, px, closed=True)
    b = smooth_angles(theta[shifted], px[shifted], closed=True)
    assert np.abs(angle_error_deg(a[shifted], b)).max() < 0.1


def test_refined_points_lie_on_a_straight_edge() -> None:
    """Contour pixels + Kroon normals -> points within noise of the true line, unbiased."""
    errs, stds = [], []
    for image, run, normal, c in straight_edge_trials(12, np.random.default_rng(10)):
        edge = refine_edge_points(image, run, contour_normals(image, run, closed=False))
        assert edge.valid.all()
        errs.append(edge.points @ normal - c)
        stds.append(edge.position_std)
        assert np.median(edge.contrast) == pytest.approx(150, abs=3)
    err = np.concatenate(errs)
    assert rms(err) < 1.15 * EDGE_CRB_17, rms(err)
    assert abs(err.mean()) < 0.003, err.mean()
    assert 0.9 < rms(err) / np.median(np.concatenate(stds)) < 1.4


def test_refined_points_lie_on_a_circle_inside_by_the_blur_curvature_shift() -> None:
    """A blurred disk's logistic edge points lie (1.68 w)^2 / (2 R) inside its edge: 0.021 px
    at R = 30 (w = 0.66 px), a little more than sigma_eff^2 / (2 R) = 0.018 from the blur."""
    radius = 30.0
    errors = []
    for image, px, truth, _ in circle_cases(radius, 4, np.random.default_rng(11)):
        edge = refine_edge_points(image, px, contour_normals(image, px))
        assert edge.valid.all()
        fit = fit_circle(edge.points)
        # circle_cases centres the disk within half a pixel of the frame centre
        assert np.abs(fit.centre - (image.shape[0] - 1) / 2).max() <= 0.5
        assert rms(fit.residuals) < 1.15 * EDGE_CRB_17
        sigma = LOGISTIC_TO_GAUSS_SIGMA * np.median(edge.width)
        errors.append(fit.radius - (radius - sigma**2 / (2 * radius)))
        # each point moved along its own filtered normal, nearly radial
        radial = np.arctan2(*(edge.points - fit.centre)[:, ::-1].T)
        assert rms(angle_error_deg(radial, truth)) < 0.3
    assert abs(np.mean(errors)) < 0.003, errors


def test_disk_centre_is_near_its_bound() -> None:
    """Issue 5: a disk of radius 20 px, centre RMS within 1.3 x its bound (0.0033 px/axis)."""
    errors = disk_centre_errors(20.0, 40, np.random.default_rng(12))
    assert rms(errors["edges"]) < 1.3 * DISK_CRB_20, rms(errors["edges"])
    assert rms(errors["opencv"]) > 3 * rms(errors["edges"])


def test_bad_input_is_refused() -> None:
    img = np.zeros((20, 20))
    ring = np.array([[5, 5], [6, 5], [7, 6], [6, 7], [5, 7], [4, 6]])
    with pytest.raises(InvalidInput, match="at least"):
        contour_normals(img, ring[:3])
    with pytest.raises(InvalidInput, match="outside"):
        contour_normals(img, ring + 15)
    with pytest.raises(InvalidInput, match=r"\(N, 2\)"):
        contour_normals(img, ring.ravel())
    with pytest.raises(InvalidInput, match="cutoff"):
        contour_normals(img, ring, cutoff_px=1.5)
    with pytest.raises(InvalidInput, match="2-D"):
        contour_normals(np.zeros(20), ring)
    with pytest.raises(InvalidInput, match="no length"):
        contour_normals(img, np.tile(ring[:1], (6, 1)))
    normals = np.tile([1.0, 0.0], (len(ring), 1))
    with pytest.raises(InvalidInput, match="both be"):
        refine_edge_points(img, ring, normals[:2])
    with pytest.raises(InvalidInput, match="no edge points"):
        refine_edge_points(img, np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(InvalidInput, match="half_length"):
        refine_edge_points(img, ring, normals, half_length=2)
    with pytest.raises(InvalidInput, match="2 x 2"):
        refine_edge_points(np.zeros((1, 20)), ring, normals)
    with pytest.raises(InvalidInput, match="S >= 6"):
        fit_edge_profiles(np.zeros((3, 5)), np.arange(5.0))
    with pytest.raises(InvalidInput, match="start"):
        fit_edge_profiles(np.zeros((3, 17)), OFFSETS, start=(np.zeros(3), np.zeros(3)))
