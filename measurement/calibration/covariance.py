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


def projection_jacobians(
    object_points: np.ndarray,
    rvec: np.ndarray,
    tvec: np.ndarray,
    camera: CameraIntrinsics,
    free: Sequence[str],
    tied_fy: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pixels (N, 2), J_intrinsics (2N, p), J_pose (2N, 6)) of object points (N, 3) seen
    from the pose (rotation vector, translation) by a pinhole camera; J_intrinsics over the
    ``free`` parameters. tied_fy: the aspect ratio is held, so fy follows fx (free has fx
    and no fy, and fx's column carries fy's share)."""
    proj, jac = cv2.projectPoints(
        np.asarray(object_points, dtype=np.float64),
        np.asarray(rvec, dtype=np.float64).reshape(3, 1),
        np.asarray(tvec, dtype=np.float64).reshape(3, 1),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    cols = [
        _INTRINSIC_BASE[n] if n in _INTRINSIC_BASE else 10 + PINHOLE_DIST_ORDER.index(n)
        for n in free
    ]
    Ji = jac[:, cols]
    if tied_fy:
        K = camera.camera_matrix
        Ji[:, list(free).index("fx")] += K[1, 1] / K[0, 0] * jac[:, _INTRINSIC_BASE["fy"]]
    return proj.reshape(-1, 2), Ji, jac[:, _POSE]


def with_tied_fy(
    covariance: np.ndarray, free: Sequence[str], camera: CameraIntrinsics
) -> tuple[np.ndarray, tuple[str, ...]]:
    """A covariance over ``free`` (fx without fy, the aspect ratio held) with fy put back
    after fx, wholly correlated with it (fy = fx * ratio): the names every consumer reads."""
    names = list(free)
    k = names.index("fx")
    T = np.eye(len(names))
    T = np.insert(T, k + 1, T[k] * camera.camera_matrix[1, 1] / camera.camera_matrix[0, 0], 0)
    return T @ covariance @ T.T, tuple([*names[: k + 1], "fy", *names[k + 1 :]])


def _jacobians(
    object_points: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    camera: CameraIntrinsics,
    free: Sequence[str],
    tied_fy: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """(J_intrinsics (2N, p), J_pose (2N, 6)) of the projections of object points (N, 3)."""
    rvec = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0]
    _, Ji, Jp = projection_jacobians(object_points, rvec, t, camera, free, tied_fy)
    return Ji, Jp


def intrinsics_covariance(
    camera: CameraIntrinsics,
    free: Sequence[str],
    object_points: Sequence[np.ndarray],
    R_cam_board: Sequence[np.ndarray],
    t_cam_board: Sequence[np.ndarray],
    residuals: Sequence[np.ndarray],
    tied_fy: bool = False,
) -> np.ndarray:
    """(p, p) covariance of the ``free`` parameters of a pinhole calibration.

    Per view: object points (N, 3) mm, the solved pose, residuals (N, 2) px. The residual
    variance is estimated with the degrees of freedom of the whole adjustment. tied_fy: see
    projection_jacobians.
    """
    p = len(free)
    S = np.zeros((p, p))
    n_obs = 0
    sq = 0.0
    for obj, R, t, r in zip(object_points, R_cam_board, t_cam_board, residuals, strict=True):
        Ji, Jp = _jacobians(obj, R, t, camera, free, tied_fy)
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


def stereo_pose_covariance(
    first: CameraIntrinsics,
    second: CameraIntrinsics,
    object_points: Sequence[np.ndarray],
    image_points: tuple[Sequence[np.ndarray], Sequence[np.ndarray]],
    R: np.ndarray,
    t: np.ndarray,
) -> np.ndarray:
    """(6 + p1 + p2) joint covariance of a stereo pair's relative pose x2 = R x1 + t
    (rotation-vector increment rad, translation mm) and the two cameras' estimated
    parameters (their ``covariance_params``; zero where a camera has no covariance).

    The pose was solved with the intrinsics fixed, from views of the board (object points
    (N, 3) mm, image points (N, 2) px per camera): it carries its own noise (the inverse
    normal matrix with the board poses marginalised, scaled by the residual variance) and
    follows the intrinsics to first order, dpose = G dtheta with G = -(A^-1 J_u' J_theta)
    over the pose and board-pose unknowns u.
    """
    p1, p2 = len(first.covariance_params), len(second.covariance_params)
    rvec = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0]
    tvec = np.asarray(t, dtype=np.float64).reshape(3, 1)
    V = len(object_points)
    n_u = 6 + 6 * V
    rows_u, rows_theta, squares, n_obs = [], [], 0.0, 0
    for v, (obj, x1, x2) in enumerate(zip(object_points, *image_points, strict=True)):
        obj = np.asarray(obj, dtype=np.float64)
        ok, rb, tb = cv2.solvePnP(
            obj, np.asarray(x1, dtype=np.float64), first.camera_matrix, first.dist_coeffs
        )
        if not ok:
            raise ValueError("a board pose could not be solved for the pose covariance")
        Rb = cv2.Rodrigues(rb)[0]
        Ji1, Jb1 = _jacobians(obj, Rb, tb, first, first.covariance_params)
        r3, t3, *d = cv2.composeRT(rb, tb, rvec, tvec)
        dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = d
        Ji2, Jc2 = _jacobians(obj, cv2.Rodrigues(r3)[0], t3, second, second.covariance_params)
        d_board = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])
        d_pose = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])
        n = len(obj)
        u1, u2 = np.zeros((2 * n, n_u)), np.zeros((2 * n, n_u))
        u1[:, 6 + 6 * v : 12 + 6 * v] = Jb1
        u2[:, :6] = Jc2 @ d_pose
        u2[:, 6 + 6 * v : 12 + 6 * v] = Jc2 @ d_board
        th1, th2 = np.zeros((2 * n, p1 + p2)), np.zeros((2 * n, p1 + p2))
        th1[:, :p1], th2[:, p1:] = Ji1, Ji2
        rows_u += [u1, u2]
        rows_theta += [th1, th2]
        for cam, rv, tv, x in ((first, rb, tb, x1), (second, r3, t3, x2)):
            proj = cv2.projectPoints(obj, rv, tv, cam.camera_matrix, cam.dist_coeffs)[0]
            squares += float(np.sum((proj.reshape(-1, 2) - np.asarray(x)) ** 2))
        n_obs += 4 * n
    Ju, Jt = np.vstack(rows_u), np.vstack(rows_theta)
    A_inv = np.linalg.inv(Ju.T @ Ju)
    s2 = squares / max(n_obs - n_u, 1)
    G = -(A_inv @ Ju.T @ Jt)[:6]
    C = np.zeros((p1 + p2, p1 + p2))
    for sl, cam in ((slice(0, p1), first), (slice(p1, p1 + p2), second)):
        if cam.covariance is not None:
            C[sl, sl] = cam.covariance
    cross = G @ C
    return np.block([[cross @ G.T + s2 * A_inv[:6, :6], cross], [cross.T, C]])
