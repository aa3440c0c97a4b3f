"""Line, plane (least squares and RANSAC) and sphere fits against exact truth; their stated
covariances against the scatter of many noisy fits."""

import numpy as np
import pytest

from measurement.errors import DegenerateFit
from measurement.fitting import fit_line, fit_plane, fit_plane_ransac, fit_sphere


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
