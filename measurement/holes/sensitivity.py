"""How the stereo calibration's uncertainty moves the stitched hole centres.

A calibration error is shared by every hole and station (a focal length or baseline a little
off scales the whole stitched part), so it enters the features as a full covariance of the
stitched centres: E = Jc C Jc^T, with C the pose's joint covariance with both cameras'
parameters (CameraPose.covariance) and Jc the centres' Jacobian by central differences. Each
difference keeps the measured hole images (each ellipse centre in frame pixels, with its
perspective correction) and redoes what the calibration touches: undistortion, the rays'
meeting points, the stitching.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from measurement.camera import CameraIntrinsics, project_points, undistort_points
from measurement.holes.stereo import StereoPair, midpoints
from measurement.holes.stitch import StationHoles, Stitched, stitch
from measurement.rig_sensitivity import Pair, calibration_jacobian

PosedCameras = tuple[tuple[CameraIntrinsics, np.ndarray, np.ndarray], ...]


@dataclass(frozen=True, eq=False)
class StationImages:
    """A station's holes as both cameras imaged them: the frame pixels (2, N, 2) of each
    hole's corrected ellipse centre in each camera, rows in ``holes.ids`` order."""

    holes: StationHoles
    frame_px: np.ndarray


def frame_pixels(ideal_px: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Ideal pixels (N, 2) (undistorted, the camera's own matrix) -> frame pixels (N, 2)."""
    rays = (
        np.column_stack([ideal_px, np.ones(len(ideal_px))]) @ np.linalg.inv(camera.camera_matrix).T
    )
    return project_points(rays, camera)


def _centres(stations: Sequence[StationImages], cameras: PosedCameras) -> list[StationHoles]:
    """The stations' hole centres from the same frame pixels through other cameras."""
    pair = StereoPair.of(*cameras)
    out = []
    for s in stations:
        ideal = [
            undistort_points(px, cam) @ cam.camera_matrix[:2, :2].T + cam.camera_matrix[:2, 2]
            for px, (cam, _, _) in zip(s.frame_px, cameras, strict=True)
        ]
        h = s.holes
        centres = midpoints(pair, *ideal)
        out.append(
            StationHoles(h.station, h.ids, centres, h.covariances, h.diameters, h.diameter_std)
        )
    return out


def stitched_centre_covariance(
    stations: Sequence[StationImages],
    cameras: PosedCameras,
    covariance: np.ndarray,
    ids: Sequence[str],
    icp_distance_mm: float | None,
) -> np.ndarray:
    """(3K, 3K) covariance of the stitched centres of holes ``ids`` (flattened x, y, z per
    hole) that the calibration's ``covariance`` (6 + p1 + p2: the second camera's pose,
    then both cameras' ``covariance_params``) causes."""

    def centres(moved: Pair) -> np.ndarray:
        fused: Stitched = stitch(_centres(stations, moved), icp_distance_mm)
        where = {h: k for k, h in enumerate(fused.ids)}
        return fused.centres[[where[h] for h in ids]].ravel()

    J = calibration_jacobian(centres, (cameras[0], cameras[1]), covariance)
    return J @ covariance @ J.T
