"""Rendered image sets of the coded sphere artefact (paper 003) for the sphere_target tests:
the three-camera rig at half resolution (2736 x 1824), its exact calibration as a bundle-
adjusted rig, a few stops of a robot path and the robot's TCP log of them, cached per
process (each set of three frames takes about 2 s to render, in windows about each sphere:
cells.spheres.artefact_radiance, the full render's frames to 1 DN in a pixel or two)."""

from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.camera import Calibration, RigSolution
from measurement.pipelines.base import InputFile, InputImage
from measurement.spheres.artefact import SphereArtefact, to_csv
from measurement.synthetic.cameras import true_calibration
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import spheres as cell
from measurement.synthetic.sensor import SensorModel

SCALE = 0.5
TOOL_MM = (0.0, 0.0, 150.0)
# the robot's base in the rig frame (camera c1's): 3.5 m in front, turned 30 degrees
R_RIG_BASE = Rotation.from_euler("z", 30, degrees=True).as_matrix()
T_RIG_BASE = np.array([0.0, 500.0, 3500.0])
SENSOR = SensorModel()


@dataclass(frozen=True, eq=False)
class SphereCell:
    artefact: cell.Artefact
    cameras: tuple[cell.RigCamera, ...]
    calibration: Calibration


@cache
def sphere_cell() -> SphereCell:
    art = cell.coded_artefact(np.random.default_rng(1))
    cams = tuple(cell.rig(scale=SCALE))
    return SphereCell(art, cams, true_calibration(cams, RigSolution("bundle", 0.0, 0.0)))


def stop_pose(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The artefact's pose at stop k (world: camera c1's frame), 2.4-2.6 m away, turning."""
    R = Rotation.from_euler("xyz", [180 + 10 * np.sin(k), 5, 20 * k], degrees=True).as_matrix()
    return R, np.array([200.0 + 60 * k, -150.0, 2450.0 + 40 * k])


@cache
def stop_frames(k: int) -> dict[str, np.ndarray]:
    c = sphere_cell()
    R, t = stop_pose(k)
    world = c.artefact.centres @ R.T + t
    rng = np.random.default_rng(100 + k)
    return {
        cam.role: exposure(cell.artefact_radiance(world, c.artefact.diameters, cam), SENSOR, rng)
        for cam in c.cameras
    }


def true_centres(k: int) -> np.ndarray:
    """The sphere centres (11, 3) at stop k in the rig frame (camera c1's)."""
    R, t = stop_pose(k)
    return sphere_cell().cameras[0].world_to_cam(sphere_cell().artefact.centres @ R.T + t)


def true_tcp(k: int) -> tuple[np.ndarray, np.ndarray]:
    """R_rig_tcp and the TCP's position at stop k in the rig frame."""
    R, t = stop_pose(k)
    ref = sphere_cell().cameras[0]
    return ref.R_world_cam.T @ R, ref.world_to_cam((R @ np.array(TOOL_MM) + t)[None])[0]


def images(stops: range) -> list[InputImage]:
    out = []
    for k in stops:
        for role, frame in stop_frames(k).items():
            out.append(InputImage.of(role, f"{role}_{k}.png", frame, k, 10.0 * k))
    return out


def robot_log(stops: range, error_mm: float = 0.2, seed: int = 3) -> tuple[bytes, np.ndarray]:
    """The robot's log of the stops (rows 1 s before, at and after each image time) in its
    base frame, each stop's logged position off the truth by ``error_mm`` in a random
    direction; and those errors (K, 3) in the base frame (logged less attained)."""
    rng = np.random.default_rng(seed)
    rows, errors = ["t,x,y,z,qw,qx,qy,qz"], []
    for k in stops:
        R, p = true_tcp(k)
        e = rng.normal(size=3)
        e *= error_mm / np.linalg.norm(e)
        p_base = R_RIG_BASE.T @ (p - T_RIG_BASE) + e
        q = Rotation.from_matrix(R_RIG_BASE.T @ R).as_quat(scalar_first=True)
        rows += [",".join(map(str, [10.0 * k + dt, *p_base, *q])) for dt in (-1, 0, 1)]
        errors.append(e)
    return "\n".join(rows).encode(), np.array(errors)


def log_file(content: bytes) -> InputFile:
    return InputFile.of("robot_log", "robot_log.csv", content)


def recipe_params(path: bool = False) -> dict:
    art = sphere_cell().artefact
    spheres = [
        {"id": str(i + 1), "x": c[0], "y": c[1], "z": c[2], "diameter": d}
        for i, (c, d) in enumerate(zip(art.centres.tolist(), art.diameters.tolist(), strict=True))
    ]
    return {"spheres": spheres, "tool_offset_mm": list(TOOL_MM), "path": path}


def rig_body(name: str = "sphere-cell") -> dict:
    """POST /api/v1/rigs's body for the cell's three cameras."""
    return {
        "name": name,
        "cameras": [
            {"role": c.role, "width": c.intrinsics.width, "height": c.intrinsics.height}
            for c in sphere_cell().cameras
        ],
    }


def cmm_report() -> bytes:
    """The rendered artefact as its CMM report: spheres 1-11."""
    art = sphere_cell().artefact
    ids = tuple(str(i + 1) for i in range(len(art.diameters)))
    return to_csv(SphereArtefact(ids, art.centres, art.diameters)).encode()
