"""Parameter covariance of a calibration, from the Jacobian of its reprojection residuals.

OpenCV reports only standard deviations; a measurement needs the correlations too (focal
length and distance, principal point and tilt trade off against each other). The covariance
of the intrinsics is the inverse normal matrix with every view's pose marginalised out (Schur
complement), scaled by the residual variance; a reference plane found by PnP with those
intrinsics inherits their uncertainty to first order.
"""

from collections.abc import Sequence

import cv2
import numpy as np

from measurement.camera import PINHOLE_DIST_ORDER, CameraIntrinsics

# Columns of cv2.projectPoints' Jacobian: rvec (3), tvec (3), fx, fy, cx, cy, then distortion.
_POSE, _INTRINSIC_BASE = slice(0, 6), {"fx": 6, "fy": 7, "cx": 8, "cy": 9}


def free_parameters(n_dist: int, fix_k3: bool) -> tuple[str, ...]:
    """Names of the pinhole parameters a calibration with ``n_dist`` coefficients estimates."""
    dist = [n for n in PINHOLE_DIST_ORDER[:n_dist] if not (fix_k3 and n == "k3")]
    return ("fx", "fy", "cx", "cy", *dist)


def _jacobians(
    object_points: np.ndarray, R: np.ndarray, t: np.ndarray, camera: CameraIntrinsics, free
) -> tuple[np.ndarray, np.ndarray]:
    """(J_intrinsics (2N, p), J_pose (2N, 6)) of the projections of object points (N, 3)."""
    rvec = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0]
    _, jac = cv2.projectPoints(
        np.asarray(object_points, dtype=np.float64),
        rvec,
        np.asarray(t, dtype=np.float64),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    cols = [
        _INTRINSIC_BASE[n] if n in _INTRINSIC_BASE else 10 + PINHOLE_DIST_ORDER.index(n)
        for n in free
    ]
    return jac[:, cols], jac[:, _POSE]


def intrinsics_covariance(
    camera: CameraIntrinsics,
    free: Sequence[str],
    object_points: Sequence[np.ndarray],
    R_cam_board: Sequence[np.ndarray],
    t_cam_board: Sequence[np.ndarray],
    residuals: Sequence[np.ndarray],
) -> np.ndarray:
    """(p, p) covariance of the ``free`` parameters of a pinhole calibration.

    Per view: object points (N, 3) mm, the solved pose, residuals (N, 2) px. The residual
    variance is estimated with the degrees of freedom of the whole adjustment.
    """
    p = len(free)
    S = np.zeros((p, p))
    n_obs = 0
    sq = 0.0
    for obj, R, t, r in zip(object_points, R_cam_board, t_cam_board, residuals, strict=True):
        Ji, Jp = _jacobians(obj, R, t, camera, free)
        Nip = Ji.T @ Jp
        S += Ji.T @ Ji - Nip @ np.linalg.solve(Jp.T @ Jp, Nip.T)
        n_obs += r.size
        sq += float((r**2).sum())
    dof = n_obs - p - 6 * len(object_points)
    if dof <= 0:
        return np.full((p, p), np.inf)
    return sq / dof * np.linalg.inv(S)


def plane_covariance(
    camera: CameraIntrinsics,
    object_points: np.ndarray,
    R_cam_plane: np.ndarray,
    t_cam_plane: np.ndarray,
    residuals: np.ndarray,
) -> np.ndarray:
    """(p + 6, p + 6) joint covariance of the camera's parameters and a PnP plane pose.

    object_points (N, 3) mm in the plane frame; residuals (N, 2) px of the PnP view. The pose
    follows the intrinsics (dp = G dtheta, G = -(Jp'Jp)^-1 Jp' Ji) and adds its own noise.
    """
    if camera.covariance is None:
        raise ValueError("the camera has no covariance to propagate")
    free = camera.covariance_params
    Ji, Jp = _jacobians(object_points, R_cam_plane, t_cam_plane, camera, free)
    A = np.linalg.inv(Jp.T @ Jp)
    G = -A @ Jp.T @ Ji
    s2 = float((residuals**2).sum()) / max(residuals.size - 6, 1)
    C = camera.covariance
    cross = G @ C
    return np.block([[C, cross.T], [cross, cross @ G.T + s2 * A]])
