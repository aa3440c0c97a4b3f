"""Camera models and the mappings between pixels, rays and a measuring plane."""

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from measurement.errors import InvalidInput

CameraModel = Literal["pinhole", "fisheye"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """One camera's intrinsic calibration.

    camera_matrix: (3, 3) float64, pixels.  dist_coeffs: (n,) float64 in OpenCV order
    (k1, k2, p1, p2[, k3[, k4, k5, k6]]) for ``pinhole``, (k1, k2, k3, k4) for ``fisheye``.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    width: int
    height: int
    model: CameraModel = "pinhole"

    def __post_init__(self) -> None:
        K = np.asarray(self.camera_matrix, dtype=np.float64)
        d = np.asarray(self.dist_coeffs, dtype=np.float64).ravel()
        if K.shape != (3, 3):
            raise InvalidInput(f"camera_matrix must be 3x3, got shape {K.shape}")
        if self.model == "fisheye" and d.size != 4:
            raise InvalidInput(f"fisheye model needs 4 distortion coefficients, got {d.size}")
        if self.model == "pinhole" and d.size not in (0, 4, 5, 8, 12, 14):
            raise InvalidInput(f"pinhole model takes 4, 5, 8, 12 or 14 coefficients, got {d.size}")
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "dist_coeffs", d)


@dataclass(frozen=True)
class PlanePose:
    """Pose of a measuring plane: ``x_cam = R_cam_plane @ x_plane + t_cam_plane`` (mm).

    The plane is Z = 0 of its own frame; points on it are (X, Y) in millimetres.
    """

    R_cam_plane: np.ndarray
    t_cam_plane: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.R_cam_plane, dtype=np.float64)
        t = np.asarray(self.t_cam_plane, dtype=np.float64).ravel()
        if R.shape != (3, 3) or t.shape != (3,):
            raise InvalidInput("plane pose needs a 3x3 rotation and a 3-vector translation")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InvalidInput("plane rotation R_cam_plane is not a proper rotation matrix")
        object.__setattr__(self, "R_cam_plane", R)
        object.__setattr__(self, "t_cam_plane", t)


@dataclass(frozen=True)
class Calibration:
    """What a pipeline gets from a calibration session: cameras by role, optional plane."""

    cameras: Mapping[str, CameraIntrinsics]
    reference_planes: Mapping[str, PlanePose] = field(default_factory=dict)

    def camera(self, role: str) -> CameraIntrinsics:
        if role not in self.cameras:
            raise InvalidInput(
                f"the calibration has no camera '{role}' (it has: {', '.join(self.cameras)})"
            )
        return self.cameras[role]

    def reference_plane(self, role: str) -> PlanePose:
        if role not in self.reference_planes:
            raise InvalidInput(
                f"the calibration has no reference plane for camera '{role}'; "
                "a planar measurement needs a reference-plane calibration"
            )
        return self.reference_planes[role]


def undistort_points(points_px: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Pixels (N, 2) -> ideal normalised image coordinates (N, 2), i.e. (X/Z, Y/Z) in the camera."""
    pts = np.ascontiguousarray(points_px, dtype=np.float64).reshape(-1, 1, 2)
    if camera.model == "fisheye":
        out = cv2.fisheye.undistortPoints(pts, camera.camera_matrix, camera.dist_coeffs)
    else:
        # OpenCV's default is 5 fixed iterations, visibly short of convergence in the corners.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        out = cv2.undistortPoints(
            pts, camera.camera_matrix, camera.dist_coeffs, None, None, None, criteria
        )
    return out.reshape(-1, 2)


def rectify_points(
    points_px: np.ndarray, camera: CameraIntrinsics, R: np.ndarray, P: np.ndarray
) -> np.ndarray:
    """Pixels (N, 2) -> pixels (N, 2) of the rectified image with rotation R (3, 3) and new
    projection P (3, 4 or 3, 3): the point form of OpenCV's undistortPoints(..., R, P)."""
    xy = undistort_points(points_px, camera)
    ray = np.column_stack([xy, np.ones(len(xy))]) @ np.asarray(R).T
    uvw = ray @ np.asarray(P)[:, :3].T
    return uvw[:, :2] / uvw[:, 2:3]


def project_points(points_cam: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Camera-frame points (N, 3) in mm -> pixels (N, 2), distortion applied."""
    pts = np.ascontiguousarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
    zero = np.zeros(3)
    if camera.model == "fisheye":
        out, _ = cv2.fisheye.projectPoints(
            pts, zero, zero, camera.camera_matrix, camera.dist_coeffs
        )
    else:
        out, _ = cv2.projectPoints(pts, zero, zero, camera.camera_matrix, camera.dist_coeffs)
    return out.reshape(-1, 2)


def image_to_plane(points_px: np.ndarray, camera: CameraIntrinsics, plane: PlanePose) -> np.ndarray:
    """Back-project pixels (N, 2) onto the plane Z = 0 of ``plane``: (N, 2) plane (X, Y) in mm.

    The viewing ray through the undistorted point meets the plane where
    ``[r1 r2 t] (X, Y, 1)^T`` is proportional to ``(x, y, 1)^T`` (the plane-to-image homography).
    """
    xy = undistort_points(points_px, camera)
    H = np.column_stack([plane.R_cam_plane[:, 0], plane.R_cam_plane[:, 1], plane.t_cam_plane])
    rays = np.column_stack([xy, np.ones(len(xy))])
    uvw = np.linalg.solve(H, rays.T).T
    if np.any(uvw[:, 2] * np.sign(np.linalg.det(H)) <= 0):
        raise InvalidInput("some points look away from the measuring plane (behind the camera)")
    return uvw[:, :2] / uvw[:, 2:3]


def plane_to_image(
    points_plane: np.ndarray, camera: CameraIntrinsics, plane: PlanePose
) -> np.ndarray:
    """Plane points (N, 2) in mm -> pixels (N, 2)."""
    p = np.asarray(points_plane, dtype=np.float64).reshape(-1, 2)
    p3 = np.column_stack([p, np.zeros(len(p))])
    cam = p3 @ plane.R_cam_plane.T + plane.t_cam_plane
    return project_points(cam, camera)
