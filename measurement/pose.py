"""The pose vocabulary: a rigid pose between two named frames, and the small pieces of
geometry built on it (cross-product matrices, the essential matrix, a camera's centre).

``Pose(R, t)`` is ``R_a_b``, ``t_a_b``: it maps points given in frame b into frame a,
``x_a = R @ x_b + t`` (docs/conventions.md). Millimetres and radians.
"""

from dataclasses import dataclass

import numpy as np

from measurement.errors import InvalidInput


def checked_rotation(
    R: np.ndarray, t: np.ndarray, what: str, dim: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """R (dim, dim) a proper rotation and t (dim,), as float64; InvalidInput naming what."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).ravel()
    if R.shape != (dim, dim) or t.shape != (dim,):
        raise InvalidInput(f"{what} needs a {dim}x{dim} rotation and a {dim}-vector translation")
    if not np.allclose(R.T @ R, np.eye(dim), atol=1e-6) or np.linalg.det(R) < 0:
        raise InvalidInput(f"{what}: the rotation is not a proper rotation matrix")
    return R, t


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrices [v]x (..., 3, 3) of vectors v (..., 3): [v]x @ w = v x w."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


@dataclass(frozen=True, eq=False)
class Pose:
    """Frame b in frame a: ``x_a = R @ x_b + t``. covariance: (6, 6) of a rotation-vector
    increment (rad) then the translation (mm), or None when unknown."""

    R: np.ndarray
    t: np.ndarray
    covariance: np.ndarray | None = None

    def __post_init__(self) -> None:
        R, t = (a.copy() for a in checked_rotation(self.R, self.t, "a pose"))  # not the caller's
        R.flags.writeable = False
        t.flags.writeable = False
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 3) or (3,) of frame b in frame a."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def inverse(self) -> "Pose":
        """Frame a in frame b (no covariance: it would need the Jacobian of the inverse)."""
        return Pose(self.R.T, camera_centre(self.R, self.t))

    def compose(self, other: "Pose") -> "Pose":
        """``self`` (b in a) after ``other`` (c in b): c in a (no covariance, as inverse)."""
        return Pose(self.R @ other.R, self.R @ other.t + self.t)

    @property
    def centre(self) -> np.ndarray:
        """Frame a's origin in frame b: for a camera's pose ``R_cam_world``, its centre."""
        return camera_centre(self.R, self.t)

    def essential(self) -> np.ndarray:
        """E = [t]x R: x_a^T E x_b = 0 for normalised image points of two cameras a and b
        (this pose: camera b in camera a)."""
        return skew(self.t) @ self.R


def rotation_angle_deg(R: np.ndarray) -> float:
    """The angle (degrees) of the rotation R (3, 3) about its axis."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def camera_centre(R_cam_world: np.ndarray, t_cam_world: np.ndarray) -> np.ndarray:
    """The camera's centre in the world frame, -R.T @ t."""
    return -np.asarray(R_cam_world).T @ np.asarray(t_cam_world).ravel()
