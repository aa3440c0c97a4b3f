"""Paper 003: a coded artefact of 11 white spheres on a robot, tracked by three cameras.

Diameters come from {35, 40, 60} mm and centre spacings from {225, 240, ..., 300} mm; every
window of three neighbouring spheres (two diameters' neighbours and the two spacings
between them) is unique, so any visible triplet names its spheres. World frame: camera c1 at
the origin looking along +Z; the artefact moves through a volume about 3 m in front.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.synthetic.cameras import ACA5472, RigCamera, look_at, make_intrinsics
from measurement.synthetic.capture import Capture, camera_truth, image_points, shoot
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Sphere

DIAMETERS = (35.0, 40.0, 60.0)
SPACINGS = tuple(225.0 + 15.0 * k for k in range(6))
BASELINES = (528.7865, 391.4946, 507.9919)  # |c1c2|, |c1c3|, |c2c3| from the paper, mm


@dataclass(frozen=True, eq=False)
class Artefact:
    """Sphere centres (11, 3) mm in the artefact frame and diameters (11,) mm."""

    centres: np.ndarray
    diameters: np.ndarray

    def triplets(self) -> list[tuple[float, ...]]:
        """(d_i, s_i, d_i+1, s_i+1, d_i+2) for each window of three spheres."""
        s = np.linalg.norm(np.diff(self.centres, axis=0), axis=1)
        d = self.diameters
        return [
            (d[i], round(s[i], 6), d[i + 1], round(s[i + 1], 6), d[i + 2])
            for i in range(len(d) - 2)
        ]


def coded_artefact(rng: np.random.Generator, n: int = 11) -> Artefact:
    """Spheres along a planar zigzag; redrawn until every triplet is unique and no two
    non-neighbouring spheres come closer than 150 mm."""
    for _ in range(1000):
        d = rng.choice(DIAMETERS, n)
        s = rng.choice(SPACINGS, n - 1)
        heading, p = 0.0, np.zeros(2)
        pts = [p.copy()]
        for k in range(n - 1):
            heading += np.deg2rad(rng.uniform(60, 110)) * (1 if k % 2 else -1)
            p = p + s[k] * np.array([np.cos(heading), np.sin(heading)])
            pts.append(p.copy())
        xy = np.array(pts) - np.mean(pts, axis=0)
        centres = np.column_stack([xy, np.zeros(n)])
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2)
        far = ~np.eye(n, dtype=bool) & (np.abs(np.subtract.outer(range(n), range(n))) > 1)
        art = Artefact(centres, d)
        if gaps[far].min() > 150 and len(set(art.triplets())) == n - 2:
            return art
    raise RuntimeError("could not draw a uniquely coded artefact")


def rig(
    scale: float = 1.0, target_distance_mm: float = 3000.0, psf_sigma_px: float = 0.8
) -> list[RigCamera]:
    """Three cameras with the paper's baselines, in a plane, all aimed at one point."""
    a, b, c = BASELINES
    x3 = (a * a + b * b - c * c) / (2 * a)
    positions = [
        np.zeros(3),
        np.array([a, 0.0, 0.0]),
        np.array([x3, -np.sqrt(b * b - x3 * x3), 0.0]),
    ]
    aim = np.array([a / 2, -150.0, target_distance_mm])
    intr = make_intrinsics(
        ACA5472, 12.0, dist_coeffs=(-0.08, 0.05, 0.0002, 0.0001, 0.0), scale=scale
    )
    cams = []
    for k, pos in enumerate(positions):
        R, t = look_at(pos, aim, np.array([0.0, -1.0, 0.0]))
        cams.append(RigCamera(f"c{k + 1}", intr, R, t, psf_sigma_px))
    return cams


def trajectory(
    n_poses: int, rng: np.random.Generator, centre: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R_world_art, t_world_art) along a smooth robot path: an arc with turning wrists."""
    poses = []
    for k in range(n_poses):
        u = k / max(n_poses - 1, 1)
        t = centre + np.array(
            [400 * np.cos(np.pi * u), 150 * np.sin(2 * np.pi * u), 300 * (u - 0.5)]
        )
        R = Rotation.from_euler(
            "xyz",
            [-90 + 25 * np.sin(np.pi * u), 20 * (u - 0.5), 40 * u + rng.uniform(-3, 3)],
            degrees=True,
        )
        poses.append((R.as_matrix(), t))
    return poses


def artefact_capture(
    art: Artefact,
    R_world_art: np.ndarray,
    t_world_art: np.ndarray,
    cams: list[RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
) -> Capture:
    world = art.centres @ R_world_art.T + t_world_art
    spheres = [
        Sphere(c, d / 2, (0.9,), shading=0.4, light_dir=(0.3, -0.5, -1.0))
        for c, d in zip(world, art.diameters, strict=True)
    ]
    frames, _ = shoot(Scene(spheres, background=(0.08,)), cams, sensor, rng)
    return Capture(
        frames,
        {
            "scene": "sphere_artefact",
            "cameras": {c.role: camera_truth(c) for c in cams},
            "diameters_mm": art.diameters.tolist(),
            "centres_artefact_mm": art.centres.tolist(),
            "R_world_artefact": R_world_art.tolist(),
            "t_world_artefact": t_world_art.tolist(),
            "centres_world_mm": world.tolist(),
            "centres_px": {c.role: image_points(c, world) for c in cams},
        },
    )
