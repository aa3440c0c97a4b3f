"""Dimensions between fitted edges and their fit uncertainty, against exact geometry and the
scatter of repeated noisy fits."""

import numpy as np
import pytest

from measurement.errors import InvalidInput
from measurement.gauging import check_dimension, dimension, fit_edge, fit_uncertainty, oriented

SIGMA = 0.002  # mm, edge point noise


def _edge_points(rng: np.random.Generator, offset: float, angle: float, n: int = 150) -> np.ndarray:
    """Points on the line x' = offset of a frame turned by ``angle``, with noise."""
    s = np.linspace(-8, 8, n)
    c, sn = np.cos(angle), np.sin(angle)
    normal, along = np.array([c, sn]), np.array([-sn, c])
    pts = offset * normal + s[:, None] * along
    return pts + rng.normal(0, SIGMA, (n, 1)) * normal


def _block(rng: np.random.Generator, length: float, tilt: float = 0.0):
    a, _ = fit_edge(_edge_points(rng, -length / 2, 0.0), "line")
    b, _ = fit_edge(_edge_points(rng, length / 2, tilt), "line")
    return a, b


def test_distance_between_parallel_edges_and_its_uncertainty() -> None:
    rng = np.random.default_rng(0)
    values, stated = [], []
    for _ in range(300):
        a, b = _block(rng, 60.0)
        values.append(dimension("distance", [a, b]))
        stated.append(fit_uncertainty("distance", [a, b]))
    values = np.array(values)
    assert abs(values.mean() - 60.0) < 3 * values.std() / np.sqrt(len(values))
    # two edges of 150 points: sigma * sqrt(2 / 150)
    assert np.median(stated) == pytest.approx(SIGMA * np.sqrt(2 / 150), rel=0.1)
    assert values.std() == pytest.approx(np.median(stated), rel=0.15)


def test_angle_between_edges_follows_the_region_axes() -> None:
    rng = np.random.default_rng(1)
    a, b = _block(rng, 40.0, tilt=np.deg2rad(30.0))
    up = np.array([0.0, 1.0])
    a, b = oriented(a, up), oriented(b, up)
    assert dimension("angle", [a, b]) == pytest.approx(30.0, abs=0.01)
    assert dimension("angle", [b, a]) == pytest.approx(150.0, abs=0.01)
    assert 0 < fit_uncertainty("angle", [a, b]) < 0.01


def test_circle_dimensions_and_roundness() -> None:
    rng = np.random.default_rng(2)
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    r = 18.0 + 0.003 * np.cos(3 * t)  # a 3-lobed form error of 0.006 mm peak to valley
    pts = np.column_stack([2 + r * np.cos(t), -1 + r * np.sin(t)])
    circle, inliers = fit_edge(pts + rng.normal(0, 1e-5, pts.shape), "circle")
    assert inliers.all()
    assert dimension("diameter", [circle]) == pytest.approx(36.0, abs=1e-4)
    assert dimension("centre_x", [circle]) == pytest.approx(2.0, abs=1e-4)
    assert dimension("roundness", [circle]) == pytest.approx(0.006, abs=2e-4)
    # the lobes' residuals count as errors correlated along the edge (a fit cannot tell a
    # form from a bias that light or texture lays along the edge): u is on the safe side
    assert 1e-4 < fit_uncertainty("diameter", [circle]) < 2e-3


def test_outliers_are_rejected() -> None:
    rng = np.random.default_rng(3)
    pts = _edge_points(rng, 5.0, 0.2)
    pts[::25] += 0.3  # burrs
    line, inliers = fit_edge(pts, "line")
    assert (~inliers).sum() == len(pts[::25])
    assert abs(line.point @ np.array([np.cos(0.2), np.sin(0.2)]) - 5.0) < 1e-3


def test_dimension_needs_matching_edges() -> None:
    check_dimension("distance", ["line", "circle"])
    with pytest.raises(InvalidInput, match="angle needs regions with edges line\\+line"):
        check_dimension("angle", ["line", "circle"])
    with pytest.raises(InvalidInput, match="diameter"):
        check_dimension("diameter", ["line"])
