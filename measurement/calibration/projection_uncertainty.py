"""Where in the image a calibration can be trusted: how far the projection of a fixed ray
through each pixel is uncertain, from the covariance of the camera's parameters.

mrcal draws this map; where the views' corners covered the image it is small, and it grows
where the lens model extrapolates. Only the intrinsics' covariance enters (a pose or a
reference plane adds its own share where a measurement uses one), to first order: for each
parameter moved by its sigma, the projection difference against the estimate
(measurement.calibration.compare) after the best-fitting rotation. That rotation is what a
principal point's uncertainty mostly is: a turn of the camera frame, which the views' poses
take up and which moves nothing measured in the calibrated frame.
"""

import numpy as np

from measurement.calibration.compare import projection_difference
from measurement.camera import CameraIntrinsics

GRID = (24, 18)  # samples across and down


def projection_sigma(
    camera: CameraIntrinsics, grid: tuple[int, int] = GRID
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """x (nx,), y (ny,) sampled pixel centres and sigma (ny, nx) px: the standard deviation,
    along its worst direction, of where the ray through each pixel projects; None without a
    covariance."""
    if camera.covariance is None or not camera.covariance_params:
        return None
    names = camera.covariance_params
    theta = camera.parameters(names)
    # a hundredth of each sigma: the tangent, where a whole sigma of a loosely held term
    # (k3 of views that miss the corners) would give a secant 10-20 % off
    steps = 0.01 * np.sqrt(np.maximum(np.diag(camera.covariance), 1e-30))
    columns = []
    for k, step in enumerate(steps):
        delta = np.zeros(len(names))
        delta[k] = step
        plus, minus = (
            projection_difference(
                camera, camera.with_parameters(names, theta + sign * delta), grid=grid
            )
            for sign in (1.0, -1.0)
        )
        columns.append((plus.difference - minus.difference) / (2 * step))
    J = np.stack(columns, axis=-1)  # (ny, nx, 2, p)
    cov = np.einsum("yxik,kl,yxjl->yxij", J, camera.covariance, J)
    worst = np.linalg.eigvalsh(cov)[..., -1]
    return plus.x, plus.y, np.sqrt(np.maximum(worst, 0.0))
