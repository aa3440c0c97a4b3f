"""How a quantity computed from a calibrated stereo pair responds to the calibration: its
Jacobian by the calibration's parameters, central differences of one standard deviation.

The parameters are those of CameraPose.covariance: the second camera's pose (a rotation-
vector increment, 3, rad; the translation, 3, mm), then both cameras' covariance_params.
A calibration error is shared by everything measured with the rig, so a result's share of
it is J C J^T with C that covariance."""

from collections.abc import Callable

import cv2
import numpy as np

from measurement.geometry import PosedCamera

Pair = tuple[PosedCamera, PosedCamera]


def calibration_jacobian(
    quantity: Callable[[Pair], np.ndarray], cameras: Pair, covariance: np.ndarray
) -> np.ndarray:
    """(M, 6 + p1 + p2) the derivatives of quantity(cameras) (M,) by the calibration's
    parameters; zero columns for the parameters the covariance holds fixed."""
    (cam1, R1, t1), (cam2, R2, t2) = cameras
    n1, n2 = cam1.covariance_params, cam2.covariance_params
    base1, base2 = cam1.parameters(n1), cam2.parameters(n2)
    rvec = cv2.Rodrigues(R2)[0].ravel()

    def at(delta: np.ndarray) -> np.ndarray:
        c1 = cam1.with_parameters(n1, base1 + delta[6 : 6 + len(n1)])
        c2 = cam2.with_parameters(n2, base2 + delta[6 + len(n1) :])
        R = cv2.Rodrigues(rvec + delta[:3])[0]
        return quantity(((c1, R1, t1), (c2, R, t2 + delta[3:6])))

    steps = np.sqrt(np.clip(np.diag(covariance), 0, None))
    J = np.zeros((len(quantity(cameras)), len(steps)))
    for j in np.flatnonzero(steps > 0):
        d = np.zeros(len(steps))
        d[j] = steps[j]
        J[:, j] = (at(d) - at(-d)) / (2 * steps[j])
    return J
