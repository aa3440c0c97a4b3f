"""Paper 004: a textured room of about 5 x 5 x 2.5 m with a few pieces of furniture, seen by a
wide-angle (fisheye, Kannala-Brandt) stereo pair of GoPro-like cameras on a small vehicle.

World frame: floor Z = 0, room centred on the origin; the rig looks along world +Y at 0.3 m
height, left camera at -baseline/2 along X.
"""

from collections.abc import Callable

import numpy as np

from measurement.synthetic.cameras import GOPRO_HERO4, RigCamera, look_at, make_intrinsics
from measurement.synthetic.capture import Capture, camera_truth, shoot
from measurement.synthetic.patterns import noise_texture
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Box

ROOM = (5000.0, 5000.0, 2500.0)
FURNITURE = (  # centre (x, y, z) and size (dx, dy, dz), mm
    ((-1200.0, 1500.0, 450.0), (800.0, 600.0, 900.0)),
    ((900.0, 1000.0, 375.0), (1200.0, 700.0, 750.0)),
    ((200.0, 2100.0, 1000.0), (500.0, 500.0, 2000.0)),
)
FISHEYE_K = (0.03, -0.01, 0.004, -0.001)


def rig(
    scale: float = 0.32,
    baseline_mm: float = 200.0,
    height_mm: float = 300.0,
    psf_sigma_px: float = 0.8,
) -> tuple[RigCamera, RigCamera]:
    intr = make_intrinsics(GOPRO_HERO4, 2.72, dist_coeffs=FISHEYE_K, model="fisheye", scale=scale)
    cams = []
    for role, sign in (("left", -1.0), ("right", 1.0)):
        eye = np.array([sign * baseline_mm / 2, -1800.0, height_mm])
        R, t = look_at(eye, eye + np.array([0.0, 1000.0, 0.0]), np.array([0.0, 0.0, 1.0]))
        cams.append(RigCamera(role, intr, R, t, psf_sigma_px))
    return cams[0], cams[1]


def room_scene(rng: np.random.Generator) -> Scene:
    textures = [noise_texture(rng, 30.0 + 20 * k, contrast=0.45) for k in range(6)]
    half = (ROOM[0] / 2, ROOM[1] / 2, ROOM[2] / 2)
    room = Box(
        half,
        lambda face, uv: textures[face](uv),
        t_world_obj=np.array([0.0, 0.0, ROOM[2] / 2]),
        inside=True,
    )
    pieces = []
    for k, (c, size) in enumerate(FURNITURE):
        tex = noise_texture(rng, 15.0 + 5 * k, mean=0.4 + 0.1 * k, contrast=0.5)

        def pattern(face: int, uv: np.ndarray, tex: Callable = tex) -> np.ndarray:
            return tex(uv)

        pieces.append(
            Box((size[0] / 2, size[1] / 2, size[2] / 2), pattern, t_world_obj=np.array(c))
        )
    return Scene([room, *pieces], background=(0.0,))


def room_capture(
    cams: tuple[RigCamera, RigCamera], sensor: SensorModel, rng: np.random.Generator
) -> Capture:
    frames, depth = shoot(
        room_scene(rng), list(cams), sensor, rng, supersample=2, adaptive=False, keep_depth=True
    )
    return Capture(
        frames,
        {
            "scene": "room",
            "cameras": {c.role: camera_truth(c) for c in cams},
            "room_mm": list(ROOM),
            "furniture": [{"centre_mm": list(c), "size_mm": list(s)} for c, s in FURNITURE],
            "baseline_mm": float(np.linalg.norm(cams[1].t_world_cam - cams[0].t_world_cam)),
        },
        depth=depth,
    )
