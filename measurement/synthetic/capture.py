"""One rendered capture: frames by camera role plus ground truth that serialises to JSON."""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from measurement.camera import project_points
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.render import Radiance, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel, expose


@dataclass(eq=False)
class Capture:
    """frames: role -> image; depth: role -> (H, W) Z in mm (dense scenes only);
    truth: JSON-ready facts (cameras, features, poses...)."""

    frames: dict[str, np.ndarray]
    truth: dict[str, Any]
    depth: dict[str, np.ndarray] = field(default_factory=dict)


def camera_truth(cam: RigCamera) -> dict[str, Any]:
    i = cam.intrinsics
    return {
        "model": i.model,
        "width": i.width,
        "height": i.height,
        "camera_matrix": i.camera_matrix.tolist(),
        "dist_coeffs": i.dist_coeffs.tolist(),
        "R_world_cam": cam.R_world_cam.tolist(),
        "t_world_cam": cam.t_world_cam.tolist(),
    }


def image_points(cam: RigCamera, points_world: np.ndarray) -> list[list[float]]:
    """Exact pixel positions (N, 2) of world points in ``cam`` (lens distortion applied)."""
    return project_points(cam.world_to_cam(np.asarray(points_world)), cam.intrinsics).tolist()


def exposure(radiance: Radiance, sensor: SensorModel, rng: np.random.Generator) -> np.ndarray:
    """One recorded frame of a rendered radiance (grey, or BGR for colour scenes); call it
    again for another frame of the same still scene with fresh noise (stacking)."""
    img = radiance.image if radiance.image.shape[2] == 3 else radiance.image[:, :, 0]
    return expose(img[:, :, ::-1] if img.ndim == 3 else img, sensor, rng)


def shoot(
    scene: Scene,
    cameras: list[RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
    supersample: int = 8,
    adaptive: bool = True,
    keep_depth: bool = False,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Frames (and optionally depth maps) of ``scene`` from every camera."""
    frames, depth = {}, {}
    for cam in cameras:
        rad = render_radiance(scene, cam, supersample=supersample, adaptive=adaptive)
        frames[cam.role] = exposure(rad, sensor, rng)
        if keep_depth:
            depth[cam.role] = rad.depth
    return frames, depth


def to_jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    return value
