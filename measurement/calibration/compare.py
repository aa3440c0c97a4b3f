"""How far two calibrations of one camera disagree where it matters: in the pixels they give.

mrcal's projection difference: each pixel of a grid over the image is turned into a ray by
the first calibration and projected back by the second. Two calibrations of one unchanged
camera may place its frame slightly turned against each other (a principal point and a small
rotation trade off), and that turn moves nothing measured with either of them; so the
rotation that best maps the first's rays onto the second's is fitted and taken out first,
over the whole image or its central part. What remains is what a recalibration changed. Rays
are taken at infinity (the distance to the scene does not enter).
"""

from dataclasses import dataclass

import numpy as np

from measurement.camera import CameraIntrinsics, project_points, undistort_points
from measurement.errors import InvalidInput
from measurement.pose import rotation_angle_deg

GRID = (48, 36)  # samples across and down
MIN_FIT_SAMPLES = 12  # a rotation fitted to fewer is not determined well


@dataclass(frozen=True, eq=False)
class ProjectionDifference:
    """x (nx,), y (ny,): the sampled pixel centres of the width x height image; difference
    (ny, nx, 2) px: where the second calibration puts the first's ray through each pixel,
    minus that pixel, after the fitted rotation (rotation_deg, the angle of that rotation;
    0 when not fitted)."""

    x: np.ndarray
    y: np.ndarray
    difference: np.ndarray
    rotation_deg: float
    width: int
    height: int

    @property
    def magnitude(self) -> np.ndarray:
        return np.linalg.norm(self.difference, axis=2)

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.magnitude**2)))

    @property
    def max_px(self) -> float:
        return float(self.magnitude.max())


def _rays(px: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    xy = undistort_points(px, camera)
    rays = np.column_stack([xy, np.ones(len(xy))])
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _best_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation R minimising sum |R a_i - b_i|^2 over unit vectors (N, 3) (Kabsch)."""
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def projection_difference(
    first: CameraIntrinsics,
    second: CameraIntrinsics,
    fit_rotation: bool = True,
    fit_radius: float = 1.0,
    grid: tuple[int, int] = GRID,
) -> ProjectionDifference:
    """The projection difference of ``second`` against ``first`` over the image.

    fit_radius: the rotation is fitted to the pixels within this fraction of the half
    diagonal from the image centre (1: the whole image; smaller: where the calibration is
    best known), and applied everywhere."""
    if (first.width, first.height) != (second.width, second.height):
        raise InvalidInput(
            f"the calibrations are of different image sizes ({first.width}x{first.height} "
            f"and {second.width}x{second.height})"
        )
    if not 0 < fit_radius <= 1:
        raise InvalidInput("fit_radius must be in (0, 1]")
    nx, ny = grid
    x = (np.arange(nx) + 0.5) * first.width / nx - 0.5
    y = (np.arange(ny) + 0.5) * first.height / ny - 0.5
    px = np.column_stack([c.ravel() for c in np.meshgrid(x, y)])
    rays = _rays(px, first)
    R = np.eye(3)
    if fit_rotation:
        centre = np.array([first.width, first.height]) / 2 - 0.5
        near = np.linalg.norm(px - centre, axis=1) <= fit_radius * np.linalg.norm(centre + 0.5)
        if near.sum() < MIN_FIT_SAMPLES:
            raise InvalidInput(
                f"fit_radius {fit_radius:g} holds {int(near.sum())} of the sampled pixels "
                f"(at least {MIN_FIT_SAMPLES} needed to fit the rotation): choose a larger one"
            )
        R = _best_rotation(rays[near], _rays(px[near], second))
    moved = project_points(rays @ R.T, second) - px
    return ProjectionDifference(
        x, y, moved.reshape(ny, nx, 2), rotation_angle_deg(R), first.width, first.height
    )
