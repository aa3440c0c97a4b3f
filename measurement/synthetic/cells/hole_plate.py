"""Paper 000: a reflective 400 x 135 mm plate with 12 holes under a 12 MP 6 mm stereo pair at
215 mm, measured from several stations (the plate moves; neighbouring stations share holes).

Part frame: plate corner at the origin, X along its length, Z up out of the top face. World
frame: Z = 0 is the table, the rig looks down from Z = 215 mm. A station is the part's pose
on the table (a shift along X plus a small turn).
"""

from dataclasses import dataclass

import numpy as np

from measurement.calibration.session import Shot, run_session
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, CameraPose
from measurement.synthetic.cameras import IMX226, RigCamera, make_intrinsics, stereo_pair
from measurement.synthetic.capture import Capture, camera_truth, image_points, shoot
from measurement.synthetic.patterns import Dots, blobs
from measurement.synthetic.render import Radiance, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Plane
from measurement.synthetic.targets import calibration_views, target_surface

PLATE_SIZE = (400.0, 135.0)
HOLE_DIAMETER = 10.0
PLATE_LEVEL = 0.55
HOLE_LEVEL = 0.06
CIRCLE_GRID = TargetSpec("circles", cols=11, rows=8, pitch_mm=10.0, dot_radius_mm=2.5)


def hole_centres() -> np.ndarray:
    """(12, 2) nominal hole centres in the part frame: 2 rows x 6, 65 mm pitch, 55 mm apart."""
    xs = 37.5 + 65.0 * np.arange(6)
    ys = np.array([40.0, 95.0])
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def rig(
    scale: float = 1.0, baseline_mm: float = 100.0, convergence_deg: float = 20.0
) -> tuple[RigCamera, RigCamera]:
    intr = make_intrinsics(
        IMX226,
        6.0,
        dist_coeffs=(-0.09, 0.06, 0.0003, -0.0002, -0.01),
        principal_offset_px=(9.0, -6.0),
        scale=scale,
    )
    return stereo_pair(intr, baseline_mm, np.zeros(3), 215.0, convergence_deg)


@dataclass(frozen=True)
class PlateFlaws:
    """Burrs at hole rims, dark defects beside them and specular highlights on the plate."""

    burrs: tuple[tuple[int, float, float, float], ...]
    defect_centres: np.ndarray
    highlight_centres: np.ndarray

    @classmethod
    def random(
        cls, rng: np.random.Generator, n_burrs: int = 8, n_defects: int = 6, n_highlights: int = 4
    ) -> "PlateFlaws":
        burrs = tuple(
            (
                int(rng.integers(12)),
                float(rng.uniform(0, 2 * np.pi)),
                float(rng.uniform(0.15, 0.5)),
                float(rng.uniform(0.1, 0.3)),
            )
            for _ in range(n_burrs)
        )
        holes = hole_centres()[rng.integers(12, size=n_defects)]
        angle = rng.uniform(0, 2 * np.pi, n_defects)
        ring = HOLE_DIAMETER / 2 + rng.uniform(1.0, 3.0, n_defects)
        defects = holes + ring[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        highlights = rng.uniform(
            [20, 20], [PLATE_SIZE[0] - 20, PLATE_SIZE[1] - 20], (n_highlights, 2)
        )
        return cls(burrs, defects, highlights)


def plate_surface(R_world_part: np.ndarray, t_world_part: np.ndarray, flaws: PlateFlaws) -> Plane:
    centres = hole_centres()
    holes = Dots(
        centres, np.full(len(centres), HOLE_DIAMETER / 2), HOLE_LEVEL, PLATE_LEVEL, flaws.burrs
    )
    spots = np.vstack([flaws.defect_centres, flaws.highlight_centres])
    sigmas = np.r_[
        np.full(len(flaws.defect_centres), 0.4), np.full(len(flaws.highlight_centres), 12.0)
    ]
    amps = np.r_[
        np.full(len(flaws.defect_centres), -0.35), np.full(len(flaws.highlight_centres), 0.4)
    ]
    pattern = blobs(spots, sigmas, amps, holes) if len(spots) else holes
    return Plane(pattern, R_world_part, t_world_part, extent=(0, PLATE_SIZE[0], 0, PLATE_SIZE[1]))


def station_pose(
    index: int, step_mm: float = 120.0, turn_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_part, t_world_part) of station ``index``: the plate slides by ``step_mm``
    along -X per station; station 0 puts its first holes under the rig."""
    a = np.deg2rad(turn_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    t = np.array([-70.0 - index * step_mm, -PLATE_SIZE[1] / 2, 0.0])
    return R, t


def _visible(cam: RigCamera, points_world: np.ndarray, margin: float) -> np.ndarray:
    px = np.array(image_points(cam, points_world))
    w, h = cam.intrinsics.width, cam.intrinsics.height
    return (
        (px[:, 0] > margin)
        & (px[:, 0] < w - margin)
        & (px[:, 1] > margin)
        & (px[:, 1] < h - margin)
    )


def station_capture(
    index: int,
    cams: tuple[RigCamera, RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
    flaws: PlateFlaws,
    turn_deg: float = 0.0,
) -> Capture:
    R, t = station_pose(index, turn_deg=turn_deg)
    frames, _ = shoot(
        Scene([plate_surface(R, t, flaws)], background=(0.02,)), list(cams), sensor, rng
    )
    centres = np.column_stack([hole_centres(), np.zeros(12)])
    world = centres @ R.T + t
    margin = 0.02 * cams[0].intrinsics.width
    seen = np.ones(12, dtype=bool)
    for cam in cams:
        seen &= _visible(cam, world, margin)
    return Capture(
        frames,
        {
            "scene": "hole_plate_station",
            "station": index,
            "cameras": {c.role: camera_truth(c) for c in cams},
            "R_world_part": R.tolist(),
            "t_world_part": t.tolist(),
            "hole_diameter_mm": HOLE_DIAMETER,
            "holes_part_mm": centres.tolist(),
            "holes_world_mm": world.tolist(),
            "holes_px": {c.role: image_points(c, world) for c in cams},
            "holes_seen_by_both": np.flatnonzero(seen).tolist(),
            "burrs": [list(b) for b in flaws.burrs],
        },
    )


def circle_grid_capture(
    cams: tuple[RigCamera, RigCamera], sensor: SensorModel, rng: np.random.Generator
) -> Capture:
    """The 10 mm circle-grid artefact lying flat under the rig (centred, axes along X, Y)."""
    pts = CIRCLE_GRID.object_points()
    t_wb = np.r_[-pts[:, :2].mean(axis=0), 0.0]
    frames, _ = shoot(
        Scene([target_surface(CIRCLE_GRID, np.eye(3), t_wb)], background=(0.02,)),
        list(cams),
        sensor,
        rng,
    )
    return Capture(
        frames,
        {
            "scene": "circle_grid",
            "cameras": {c.role: camera_truth(c) for c in cams},
            "pitch_mm": CIRCLE_GRID.pitch_mm,
            "cols": CIRCLE_GRID.cols,
            "rows": CIRCLE_GRID.rows,
            "centres_world_mm": (pts + t_wb).tolist(),
            "centres_px": {c.role: image_points(c, pts + t_wb) for c in cams},
        },
    )


CALIBRATION_BOARD = TargetSpec("chessboard", cols=11, rows=8, pitch_mm=15.0)  # 12 x 9 squares


def station_prior(cam: RigCamera, index: int, turn_deg: float = 0.0) -> dict[str, object]:
    """The hole_array prior of station ``index`` as a user would write it from the stage's
    nominal position (the plate's real small turn is not in it): the part origin from the
    point below the reference camera's image centre, in the plate plane's image-aligned
    axes (X to image right, Y to image up), and the part's turn."""
    R, t = station_pose(index, turn_deg=turn_deg)
    axis, eye = cam.R_world_cam[:, 2], cam.t_world_cam
    foot = eye - axis * eye[2] / axis[2]  # the optical axis meets the table (Z = 0)
    normal = np.array([0.0, 0.0, 1.0])
    x = cam.R_world_cam[:, 0] - (cam.R_world_cam[:, 0] @ normal) * normal
    x /= np.linalg.norm(x)
    y = np.cross(normal, x)
    d = t - foot
    turn = np.degrees(np.arctan2(R[:, 0] @ y, R[:, 0] @ x))
    return {"station": index, "origin_mm": (float(d @ x), float(d @ y)), "turn_deg": float(turn)}


def recipe_params(cam: RigCamera, stations: int = 3) -> dict[str, object]:
    """hole_array parameters for the plate: its 12 holes (ids 01-12, row by row) and the
    stations' priors."""
    holes = [
        {"id": f"{k + 1:02d}", "x": float(x), "y": float(y), "diameter": HOLE_DIAMETER}
        for k, (x, y) in enumerate(hole_centres())
    ]
    return {
        "holes": holes,
        "stations": [station_prior(cam, k) for k in range(stations)],
        "distance_mm": (150.0, 400.0),
    }


def station_radiances(
    index: int,
    cams: tuple[RigCamera, RigCamera],
    flaws: PlateFlaws,
    turn_deg: float = 0.0,
    supersample: int = 8,
) -> dict[str, Radiance]:
    """The rendered radiance of station ``index`` per camera role: expose it again and again
    (capture.exposure) for repeated captures of the still part."""
    R, t = station_pose(index, turn_deg=turn_deg)
    scene = Scene([plate_surface(R, t, flaws)], background=(0.02,))
    return {c.role: render_radiance(scene, c, supersample) for c in cams}


def hole_pixel(cam: RigCamera, station: int, hole: int, turn_deg: float = 0.0) -> np.ndarray:
    """(2,) the exact pixel of hole ``hole`` (0-based, row by row) at a station."""
    R, t = station_pose(station, turn_deg=turn_deg)
    return np.array(image_points(cam, np.r_[hole_centres()[hole], 0.0][None] @ R.T + t)[0])


def cover_hole(
    frame: np.ndarray, cam: RigCamera, station: int, hole: int, turn_deg: float = 0.0
) -> np.ndarray:
    """A copy of a station's frame with hole ``hole`` painted over in the plate's grey (as
    a lid, or dirt, would hide it), 1.5 x its image radius."""
    centre = hole_pixel(cam, station, hole, turn_deg)
    radius = 0.75 * HOLE_DIAMETER * cam.intrinsics.camera_matrix[0, 0] / cam.t_world_cam[2]
    yy, xx = np.mgrid[: frame.shape[0], : frame.shape[1]]
    out = frame.copy()
    covered = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < radius**2
    out[covered] = np.median(
        frame[~covered & ((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < (2 * radius) ** 2)]
    )
    return out


def calibrate_rig(
    cams: tuple[RigCamera, RigCamera], views: int, sensor: SensorModel, rng: np.random.Generator
) -> Calibration:
    """The rig's calibration as a user computes it: rendered views of the paper's chessboard
    through a stereo calibration session (never the truth), with the right camera's pose."""
    captures = calibration_views(CALIBRATION_BOARD, list(cams), views, sensor, rng)
    shots = {
        c.role: [
            Shot(f"v{k:02d}", f"{c.role}{k:02d}", v.frames[c.role]) for k, v in enumerate(captures)
        ]
        for c in cams
    }
    sizes = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in cams}
    result = run_session(shots, CALIBRATION_BOARD, "pinhole_k3", "stereo", sizes, lambda f, s: None)
    pair = result.stereo[(cams[0].role, cams[1].role)]
    return Calibration(
        {r: c.calibration.intrinsics for r, c in result.cameras.items()},
        {},
        {cams[1].role: CameraPose(cams[0].role, pair.R, pair.t, pair.pose_covariance)},
    )


def true_calibration(cams: tuple[RigCamera, RigCamera]) -> Calibration:
    """The rig's exact calibration, for tests that separate the pipeline's error from the
    calibration's: both cameras and the second's pose in the first's frame."""
    ref, other = cams
    R = other.R_world_cam.T @ ref.R_world_cam
    t = other.R_world_cam.T @ (ref.t_world_cam - other.t_world_cam)
    return Calibration(
        {c.role: c.intrinsics for c in cams}, {}, {other.role: CameraPose(ref.role, R, t)}
    )
