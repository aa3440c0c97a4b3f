"""Line, plane (least squares and RANSAC), sphere and ellipse fits against exact truth; their
stated covariances against the scatter of many noisy fits."""

import cv2
import numpy as np
import pytest

from measurement.errors import DegenerateFit
from measurement.fitting import (
    EllipseFit,
    fit_ellipse,
    fit_line,
    fit_plane,
    fit_plane_ransac,
    fit_sphere,
)


def _ratio(samples: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.std(samples, axis=0) / np.sqrt(np.diag(cov))


def test_line_fit_and_covariance() -> None:
    rng = np.random.default_rng(0)
    t = rng.uniform(-20, 20, 200)
    angle = 0.3
    d = np.array([np.cos(angle), np.sin(angle)])
    base = np.array([5.0, -2.0]) + t[:, None] * d
    exact = fit_line(base)
    assert abs(abs(exact.direction @ d) - 1) < 1e-12 and exact.residual_rms < 1e-12
    angles, offsets = [], []
    for _ in range(300):
        fit = fit_line(base + rng.normal(0, 0.05, base.shape))
        a = np.arctan2(fit.direction[1], fit.direction[0])
        angles.append((a - angle + np.pi / 2) % np.pi - np.pi / 2)
        n = np.array([-d[1], d[0]])
        offsets.append((fit.point - base.mean(axis=0)) @ n)
    r = _ratio(np.column_stack([angles, offsets]), fit.covariance)
    assert np.all((r > 0.8) & (r < 1.25)), r


def test_plane_fit_ransac_and_covariance() -> None:
    rng = np.random.default_rng(1)
    n = np.array([0.2, -0.3, 0.93])
    n /= np.linalg.norm(n)
    u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    uv = rng.uniform(-50, 50, (400, 2))
    pts = 100 * n + uv[:, :1] * u + uv[:, 1:] * v
    offsets = []
    for _ in range(200):
        noisy = pts + rng.normal(0, 0.02, (len(pts), 1)) * n
        fit = fit_plane(noisy)
        # distance of the plane from the origin along n (the centroid lies on that axis)
        offsets.append(-fit.d * np.sign(fit.normal @ n) - 100)
    assert abs(np.std(offsets) / np.sqrt(fit.covariance[2, 2]) - 1) < 0.25
    outliers = rng.uniform(-60, 60, (150, 3)) + 100 * n
    mixed = np.vstack([pts + rng.normal(0, 0.02, (len(pts), 1)) * n, outliers])
    fit, inliers = fit_plane_ransac(mixed, 0.1, rng)
    assert abs(abs(fit.normal @ n) - 1) < 1e-5
    assert inliers[:400].mean() > 0.99 and inliers[400:].mean() < 0.05
    with pytest.raises(DegenerateFit):
        fit_plane(np.column_stack([np.arange(10.0), np.arange(10.0), np.arange(10.0)]))


def test_sphere_fit_and_covariance() -> None:
    rng = np.random.default_rng(2)
    dirs = rng.normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = dirs[dirs[:, 2] > -0.2]  # a cap, as a camera sees it
    centre, radius = np.array([10.0, -5.0, 300.0]), 20.0
    pts = centre + radius * dirs
    exact = fit_sphere(pts)
    assert np.allclose(exact.centre, centre, atol=1e-9) and abs(exact.radius - radius) < 1e-9
    est = []
    for _ in range(200):
        fit = fit_sphere(pts + rng.normal(0, 0.05, pts.shape))
        est.append([*(fit.centre - centre), fit.radius - radius])
    r = _ratio(np.array(est), fit.covariance)
    assert np.all((r > 0.75) & (r < 1.3)), r
    with pytest.raises(DegenerateFit):
        fit_sphere(np.column_stack([rng.normal(size=(20, 2)), np.zeros(20)]))


def _ellipse_points(params: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 2) points at ellipse parameters t (N,) of params (cx, cy, a, b, angle)."""
    cx, cy, a, b, angle = params
    c, s = np.cos(angle), np.sin(angle)
    local = np.column_stack([a * np.cos(t), b * np.sin(t)])
    return np.array([cx, cy]) + local @ np.array([[c, -s], [s, c]]).T


def _ellipse_error(fit: EllipseFit, truth: np.ndarray) -> np.ndarray:
    """(5,) fitted minus true (cx, cy, a, b, angle), the angle difference wrapped to +-pi/2."""
    d = np.r_[fit.centre, fit.a, fit.b, fit.angle] - truth
    d[4] = (d[4] + np.pi / 2) % np.pi - np.pi / 2
    return d


ELLIPSES = [
    np.array([120.0, -40.0, 30.0, 12.0, 0.7]),
    np.array([-3.0, 8.0, 5.0, 4.5, -1.4]),  # nearly round, major axis nearly vertical
    np.array([640.0, 480.0, 200.0, 20.0, 0.0]),  # long and thin, axis-aligned (pixel scale)
]


@pytest.mark.parametrize("truth", ELLIPSES)
def test_ellipse_fit_exact_on_full_and_partial_arcs(truth: np.ndarray) -> None:
    for start, span in [(0.0, 2 * np.pi), (0.4, np.deg2rad(120))]:
        t = start + np.linspace(0, span, 60, endpoint=span < 2 * np.pi)
        fit = fit_ellipse(_ellipse_points(truth, t))
        tolerance = 1e-9 * np.r_[np.full(4, truth[2]), 1.0]  # lengths relative to a; rad
        assert np.all(np.abs(_ellipse_error(fit, truth)) < tolerance)
        assert fit.a >= fit.b and -np.pi / 2 < fit.angle <= np.pi / 2
        assert fit.residual_rms < 1e-9 * truth[2] and fit.residuals.shape == (60,)


@pytest.mark.parametrize("truth", ELLIPSES)
def test_ellipse_fit_agrees_with_opencv_on_exact_points(truth: np.ndarray) -> None:
    pts = _ellipse_points(truth, np.linspace(0, 2 * np.pi, 90, endpoint=False))
    (cx, cy), (w, h), deg = cv2.fitEllipse(pts.astype(np.float32))
    major_deg = deg if w >= h else deg - 90  # OpenCV's width lies along its angle
    opencv = np.r_[cx, cy, max(w, h) / 2, min(w, h) / 2, np.deg2rad(major_deg)]
    d = _ellipse_error(fit_ellipse(pts), opencv)
    # float32 input points: about 1e-7 relative
    assert np.all(np.abs(d) < 1e-6 * np.r_[np.full(4, truth[2]), 1.0]), d


@pytest.mark.parametrize(
    ("start", "span", "sigma"),
    [(0.0, 2 * np.pi, 0.05), (0.3, np.deg2rad(150), 0.05), (0.3, np.deg2rad(90), 0.02)],
)
def test_ellipse_fit_covariance_matches_monte_carlo(
    start: float, span: float, sigma: float
) -> None:
    rng = np.random.default_rng(3)
    truth = ELLIPSES[0]
    base = _ellipse_points(truth, start + np.linspace(0, span, 120, endpoint=span < 2 * np.pi))
    errors, covariances = [], []
    for _ in range(300):
        fit = fit_ellipse(base + rng.normal(0, sigma, base.shape))
        errors.append(_ellipse_error(fit, truth))
        covariances.append(fit.covariance)
    errors = np.array(errors)
    r = _ratio(errors, np.mean(covariances, axis=0))
    assert np.all((r > 0.8) & (r < 1.25)), r
    # no bias: the mean error lies within 4 standard errors (of 300 trials) of zero
    assert np.all(np.abs(errors.mean(axis=0)) < 4 / np.sqrt(300) * errors.std(axis=0))


def test_degenerate_ellipse_inputs_raise() -> None:
    s = np.linspace(-2, 2, 40)
    with pytest.raises(DegenerateFit, match="at least 5"):
        fit_ellipse(_ellipse_points(ELLIPSES[0], np.arange(4.0)))
    with pytest.raises(DegenerateFit, match="collinear"):
        fit_ellipse(np.column_stack([s, 2 * s + 1]))
    # points on conics that are not ellipses
    hyperbola = np.column_stack([np.cosh(s), np.sinh(s)])
    parabola = np.column_stack([s, s**2])
    line_pair = np.vstack([np.column_stack([s, s]), np.column_stack([s, -s])])
    for points in (hyperbola, np.vstack([hyperbola, -hyperbola]), parabola, line_pair):
        with pytest.raises(DegenerateFit, match="no ellipse fits"):
            fit_ellipse(points)
    circle = _ellipse_points(np.array([1.0, 2.0, 5.0, 5.0, 0.0]), np.linspace(0, 6, 30))
    with pytest.raises(DegenerateFit, match="circle"):
        fit_ellipse(circle)
