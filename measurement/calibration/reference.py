"""Reference plane for planar gauging: the pose of the surface a target lies on (paper 001).

A target of known thickness is laid on the measuring area and found by PnP; the measuring
plane is the target's own plane moved by the thickness away from the camera.
"""

import cv2
import numpy as np

from measurement.calibration.covariance import plane_covariance
from measurement.calibration.mono import CRITERIA, View
from measurement.camera import CameraIntrinsics, PlanePose
from measurement.errors import NotConverged
from measurement.pose import camera_centre


def reference_plane(
    view: View, camera: CameraIntrinsics, thickness_mm: float
) -> tuple[PlanePose, float]:
    """(PlanePose of the measuring surface, reprojection RMS in px) from one target view.

    The plane frame keeps the target's X, Y axes and origin (dropped onto the surface).
    """
    obj, img = view.object_points, view.image_points
    if camera.model == "fisheye":
        und = cv2.fisheye.undistortPoints(
            img.reshape(-1, 1, 2), camera.camera_matrix, camera.dist_coeffs
        ).reshape(-1, 2)
        K, d, pts = np.eye(3), np.zeros(5), und
    else:
        K, d, pts = camera.camera_matrix, camera.dist_coeffs, img
    ok, rvec, tvec = cv2.solvePnP(obj, pts, K, d, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise NotConverged(f"PnP failed on reference view '{view.name}'")
    rvec, tvec = cv2.solvePnPRefineLM(obj, pts, K, d, rvec, tvec, CRITERIA)
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.ravel()
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, d)
    rms = float(np.sqrt(((proj.reshape(-1, 2) - pts) ** 2).sum(axis=1).mean()))
    if camera.model == "fisheye":
        rms *= float(camera.camera_matrix[0, 0])
    camera_z = camera_centre(R, t)[2]  # the camera's side of the target, in target coordinates
    drop = np.array([0.0, 0.0, -np.sign(camera_z) * thickness_mm])
    t_plane = t + R @ drop
    cov = None
    # the plane's covariance comes from the pinhole projection's Jacobian: none for fisheye
    if camera.covariance is not None and camera.model != "fisheye":
        residuals = img - proj.reshape(-1, 2)
        cov = plane_covariance(camera, obj - drop, R, t_plane, residuals)
    return PlanePose(R, t_plane, cov), rms
