"""Synthetic cameras and rigs: sensors in physical units, lenses, poses in a world frame.

Poses follow the library convention: ``R_world_cam``, ``t_world_cam`` map camera-frame points
to the world (x_world = R_world_cam @ x_cam + t_world_cam). The camera looks along its +Z,
with +X to the right of the image and +Y down.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from measurement.camera import Calibration, CameraIntrinsics, CameraModel, CameraPose, RigSolution


@dataclass(frozen=True)
class SensorSpec:
    """width, height in pixels; pixel pitch in micrometres."""

    width: int
    height: int
    pixel_um: float


IMX178 = SensorSpec(3072, 2048, 2.4)  # paper 001 (resolution inferred from the model name)
IMX226 = SensorSpec(4000, 3000, 1.85)  # paper 000
ACA5472 = SensorSpec(5472, 3648, 2.4)  # paper 003
GOPRO_HERO4 = SensorSpec(4000, 3000, 1.55)  # paper 004


def make_intrinsics(
    sensor: SensorSpec,
    focal_mm: float,
    dist_coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0),
    principal_offset_px: tuple[float, float] = (0.0, 0.0),
    model: CameraModel = "pinhole",
    scale: float = 1.0,
) -> CameraIntrinsics:
    """A lens of ``focal_mm`` on ``sensor``; the principal point sits at the sensor centre,
    ((W - 1) / 2, (H - 1) / 2) in the pixel-centre convention, plus the offset.

    scale < 1 bins the sensor (fewer, larger pixels: same field of view), for fast tests.
    """
    w, h = round(sensor.width * scale), round(sensor.height * scale)
    f_px = focal_mm / (sensor.pixel_um * 1e-3) * (w / sensor.width)
    cx = (w - 1) / 2 + principal_offset_px[0] * scale
    cy = (h - 1) / 2 + principal_offset_px[1] * scale
    K = np.array([[f_px, 0.0, cx], [0.0, f_px, cy], [0.0, 0.0, 1.0]])
    return CameraIntrinsics(K, np.array(dist_coeffs, dtype=np.float64), w, h, model)


@dataclass(frozen=True, eq=False)
class RigCamera:
    """A posed camera of a synthetic rig; psf_sigma_px: its lens's point spread function, a
    Gaussian of that sigma in pixels (diffraction and residual defocus), which the renderer
    applies to the scene before each pixel integrates it."""

    role: str
    intrinsics: CameraIntrinsics
    R_world_cam: np.ndarray
    t_world_cam: np.ndarray
    psf_sigma_px: float = 0.0

    def world_to_cam(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) camera-frame points."""
        return (np.asarray(points_world) - self.t_world_cam) @ self.R_world_cam


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_cam, t_world_cam) of a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that should point up in the image (camera -Y).
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z]), eye


def stereo_pair(
    intrinsics: CameraIntrinsics,
    baseline_mm: float,
    target: np.ndarray,
    distance_mm: float,
    convergence_deg: float = 0.0,
    psf_sigma_px: float = 0.0,
) -> tuple[RigCamera, RigCamera]:
    """Left and right cameras ``baseline_mm`` apart along world X, ``distance_mm`` above
    ``target`` along world +Z, looking down -Z with world +X to the image right (so the left
    camera sits at camera -X of the right one), each turned inwards by half the convergence."""
    up = np.array([0.0, 1.0, 0.0])
    target = np.asarray(target, dtype=np.float64)
    cams = []
    for role, sign in (("left", -1.0), ("right", 1.0)):
        eye = target + np.array([sign * baseline_mm / 2, 0.0, distance_mm])
        aim_offset = np.tan(np.deg2rad(convergence_deg / 2)) * distance_mm
        aim = target + np.array([sign * (baseline_mm / 2 - aim_offset), 0.0, 0.0])
        R, t = look_at(eye, aim, up)
        cams.append(RigCamera(role, intrinsics, R, t, psf_sigma_px))
    return cams[0], cams[1]


def true_calibration(cameras: Sequence[RigCamera], rig: RigSolution | None = None) -> Calibration:
    """The rig's exact calibration, for tests and benchmarks that separate a pipeline's error
    from the calibration's: every camera's true intrinsics and each further camera's pose in
    the first one's frame; ``rig``: how a rig of three or more says it was solved."""
    ref = cameras[0]
    poses = {
        c.role: CameraPose(
            ref.role,
            c.R_world_cam.T @ ref.R_world_cam,
            c.R_world_cam.T @ (ref.t_world_cam - c.t_world_cam),
        )
        for c in cameras[1:]
    }
    return Calibration({c.role: c.intrinsics for c in cameras}, {}, poses, rig)
