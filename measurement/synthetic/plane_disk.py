"""A disk printed on (or cut through) a plane, seen by a calibrated camera: the scene of the
circle_gauge pipeline, rendered by the common ray caster (measurement.synthetic.render)."""

from dataclasses import dataclass

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.capture import shoot
from measurement.synthetic.patterns import Dots
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Plane


@dataclass(frozen=True)
class PlaneDiskScene:
    """Truth of one render: the disk (centre_mm (2,), radius_mm) on the plane Z = 0; grey
    levels in DN of the given bit depth."""

    camera: CameraIntrinsics
    plane: PlanePose
    centre_mm: tuple[float, float]
    radius_mm: float
    disk_level: float = 50.0
    background_level: float = 200.0
    blur_sigma_px: float = 1.0
    noise_sigma: float = 2.0
    bit_depth: int = 8
    supersample: int = 16


def render_plane_disk(scene: PlaneDiskScene, rng: np.random.Generator) -> np.ndarray:
    """Render the scene: (H, W) uint8 or uint16 grey image."""
    white = 255.0 if scene.bit_depth == 8 else 65535.0
    disk = Dots(
        np.array([scene.centre_mm], dtype=np.float64),
        np.array([scene.radius_mm]),
        scene.disk_level / white,
        scene.background_level / white,
    )
    # the plane frame is the world frame here
    R_world_cam = scene.plane.R_cam_plane.T
    cam = RigCamera(
        "c1", scene.camera, R_world_cam, -R_world_cam @ scene.plane.t_cam_plane, scene.blur_sigma_px
    )
    sensor = SensorModel(
        bit_depth=scene.bit_depth,
        white_level=white,
        noise_sigma_dn=scene.noise_sigma,
    )
    frames, _ = shoot(Scene([Plane(disk)]), [cam], sensor, rng, supersample=scene.supersample)
    return frames["c1"]


def demo_scene(
    centre_mm: tuple[float, float] = (1.5, -2.0), radius_mm: float = 8.0, noise_sigma: float = 2.0
) -> PlaneDiskScene:
    """A 640 x 480 camera 250 mm above a slightly tilted plane (about 0.23 mm per pixel)."""
    camera = CameraIntrinsics(
        camera_matrix=np.array([[1100.0, 0.0, 322.5], [0.0, 1100.0, 237.5], [0.0, 0.0, 1.0]]),
        dist_coeffs=np.array([-0.08, 0.02, 0.0005, -0.0003, 0.0]),
        width=640,
        height=480,
    )
    R, _ = cv2.Rodrigues(np.array([0.06, -0.04, 0.01]))
    plane = PlanePose(R_cam_plane=R, t_cam_plane=np.array([-2.0, 3.0, 250.0]))
    return PlaneDiskScene(camera, plane, centre_mm, radius_mm, noise_sigma=noise_sigma)
