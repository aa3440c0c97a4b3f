"""Propagation of a calibration's parameter covariance (and the part height's uncertainty)
into measured values, by central differences: u_cal^2 = diag(J C J^T)."""

from collections.abc import Callable

import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose

Evaluate = Callable[[CameraIntrinsics, PlanePose], np.ndarray]
"""evaluate(camera, measuring plane) -> values (M,), recomputed from the same image points."""


def calibration_uncertainty(
    evaluate: Evaluate,
    camera: CameraIntrinsics,
    plane: PlanePose,
    height_mm: float,
    height_std_mm: float = 0.0,
) -> tuple[np.ndarray, bool]:
    """(standard uncertainties (M,) of the values, whether the calibration's covariance was in).

    ``plane`` is the reference plane; values are measured on it raised by ``height_mm``, whose
    standard uncertainty ``height_std_mm`` enters as one more independent parameter. Without a
    joint plane covariance only the height contributes.
    """
    have_cov = plane.covariance is not None and camera.covariance is not None
    names = camera.covariance_params if have_cov else ()
    p = len(names)
    cov = np.zeros((p + 7, p + 7))
    if have_cov and plane.covariance is not None:
        cov[: p + 6, : p + 6] = plane.covariance
    cov[-1, -1] = height_std_mm**2
    active = np.flatnonzero(np.diag(cov) > 0)
    if active.size == 0:
        return np.zeros_like(evaluate(camera, plane.raised(height_mm))), have_cov
    base = camera.parameters(names)

    def at(delta: np.ndarray) -> np.ndarray:
        cam = camera.with_parameters(names, base + delta[:p]) if p else camera
        return evaluate(cam, plane.perturbed(delta[p : p + 6]).raised(height_mm + delta[-1]))

    steps = np.sqrt(np.diag(cov))
    J = []
    for j in active:
        d = np.zeros(p + 7)
        d[j] = steps[j]
        J.append((at(d) - at(-d)) / (2 * steps[j]))
    Ja = np.array(J).T  # (M, active)
    var = np.einsum("mi,ij,mj->m", Ja, cov[np.ix_(active, active)], Ja)
    return np.sqrt(np.maximum(var, 0.0)), have_cov
