"""Paper 002: a pipe flange with a coloured interface ring, tilted at known angles, 0.5-3 m in
front of a fixed-baseline stereo camera, against a textured wall.

World frame = the left camera's frame (X right, Y down, Z forward). Colours are RGB
radiance; frames come out BGR.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.synthetic.cameras import RigCamera, SensorSpec, make_intrinsics
from measurement.synthetic.capture import Capture, camera_truth, shoot
from measurement.synthetic.patterns import noise_texture
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Plane

SENSOR = SensorSpec(1280, 960, 3.75)
FACE_RADIUS = 150.0
BORE_RADIUS = 90.0
RING = (105.0, 125.0)  # the coloured interface ring, inner and outer radius, mm
RING_RGB = (0.85, 0.25, 0.1)


def rig(
    baseline_mm: float = 120.0, scale: float = 1.0, psf_sigma_px: float = 0.8
) -> tuple[RigCamera, RigCamera]:
    intr = make_intrinsics(
        SENSOR,
        6.0,
        dist_coeffs=(-0.05, 0.02, 0.0, 0.0, 0.0),
        principal_offset_px=(4.0, -3.0),
        scale=scale,
    )
    left = RigCamera("left", intr, np.eye(3), np.zeros(3), psf_sigma_px)
    right = RigCamera("right", intr, np.eye(3), np.array([baseline_mm, 0.0, 0.0]), psf_sigma_px)
    return left, right


def flange_pose(
    distance_mm: float, tilt_x_deg: float, tilt_y_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_flange, t_world_flange): the face centre on the left optical axis at
    ``distance_mm``, facing the camera (its +Z towards it), tilted about X then Y."""
    face_camera = Rotation.from_euler("x", 180, degrees=True)
    tilt = Rotation.from_euler("xy", [tilt_x_deg, tilt_y_deg], degrees=True)
    return (tilt * face_camera).as_matrix(), np.array([0.0, 0.0, distance_mm])


def flange_capture(
    distance_mm: float,
    tilt_x_deg: float,
    tilt_y_deg: float,
    cams: tuple[RigCamera, RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
) -> Capture:
    R, t = flange_pose(distance_mm, tilt_x_deg, tilt_y_deg)
    face_texture = noise_texture(rng, 8.0, mean=0.55, contrast=0.25, channels=3)
    wall_texture = noise_texture(rng, 40.0, mean=0.45, contrast=0.4, channels=3)
    ring = np.asarray(RING_RGB)

    def face(xy: np.ndarray) -> np.ndarray:
        r = np.hypot(xy[:, 0], xy[:, 1])
        v = face_texture(xy)
        v[(r >= RING[0]) & (r <= RING[1])] = ring
        v[r < BORE_RADIUS] = 0.03
        v[r > FACE_RADIUS] = np.nan  # outside the face: see through to the wall
        return v

    flange = Plane(
        face,
        R,
        t,
        extent=(-FACE_RADIUS, FACE_RADIUS, -FACE_RADIUS, FACE_RADIUS),
        channels=3,
        see_through_nan=True,
    )
    wall = Plane(wall_texture, np.eye(3), np.array([0.0, 0.0, distance_mm + 1500.0]), channels=3)
    frames, depth = shoot(
        Scene([flange, wall], background=(0.0, 0.0, 0.0)),
        list(cams),
        sensor,
        rng,
        supersample=2,
        adaptive=False,
        keep_depth=True,
    )
    normal = R[:, 2]
    capture = Capture(
        frames,
        {
            "scene": "flange",
            "cameras": {c.role: camera_truth(c) for c in cams},
            "distance_mm": distance_mm,
            "tilt_deg": [tilt_x_deg, tilt_y_deg],
            "centre_world_mm": t.tolist(),
            "normal_world": normal.tolist(),
            "plane_world": [*normal.tolist(), float(-normal @ t)],
            "ring_radii_mm": list(RING),
            "face_radius_mm": FACE_RADIUS,
            "bore_radius_mm": BORE_RADIUS,
        },
        depth=depth,
    )
    return capture
