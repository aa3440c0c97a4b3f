"""The library against exact truth: camera mappings, circle fits, decisions (edge fits:
test_edges)."""

import numpy as np
import pytest

from measurement.camera import image_to_plane, plane_to_image
from measurement.errors import DegenerateFit, InvalidInput
from measurement.fitting import fit_circle
from measurement.synthetic.plane_disk import demo_scene
from measurement.tolerance import Tolerance, judge


def test_plane_back_projection_inverts_projection() -> None:
    scene = demo_scene()
    pts = np.random.default_rng(0).uniform(-40, 40, (200, 2))
    back = image_to_plane(plane_to_image(pts, scene.camera, scene.plane), scene.camera, scene.plane)
    assert np.abs(back - pts).max() < 1e-8


def test_circle_fit_exact_and_covariance() -> None:
    rng = np.random.default_rng(2)
    t = rng.uniform(0, 2 * np.pi, 500)
    pts = np.column_stack([3 + 7 * np.cos(t), -2 + 7 * np.sin(t)])
    exact = fit_circle(pts)
    assert np.allclose(exact.centre, [3, -2], atol=1e-10) and exact.radius == pytest.approx(7)
    errs = []
    for _ in range(300):
        noisy = fit_circle(pts + rng.normal(0, 0.01, pts.shape))
        errs.append([*noisy.centre - [3, -2], noisy.radius - 7])
    predicted = np.sqrt(np.diag(noisy.covariance))
    actual = np.std(errs, axis=0)
    assert np.all((actual / predicted > 0.8) & (actual / predicted < 1.25)), (actual, predicted)


def test_degenerate_circle_inputs_raise() -> None:
    with pytest.raises(DegenerateFit):
        fit_circle(np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]]))
    with pytest.raises(DegenerateFit):
        fit_circle(np.array([[0, 0], [1, 0], [0, 1.0]]))


@pytest.mark.parametrize(
    ("measured", "u", "passed", "decision"),
    [
        (10.00, 0.01, True, "conforms"),
        (10.045, 0.01, True, "not_proven"),
        (10.06, 0.001, False, "does_not_conform"),
        (9.955, 0.01, True, "not_proven"),
        (10.055, 0.01, False, "not_proven"),
        (10.04, None, True, "conforms"),
    ],
)
def test_conformance_decision(
    measured: float, u: float | None, passed: bool, decision: str
) -> None:
    j = judge(measured, u, Tolerance(10.0, -0.05, 0.05))
    assert (j.passed, j.decision) == (passed, decision)
    assert j.deviation == pytest.approx(measured - 10.0)


def test_tolerance_limits_must_be_ordered() -> None:
    with pytest.raises(InvalidInput):
        Tolerance(1.0, 0.1, -0.1)
