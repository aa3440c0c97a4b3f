"""Paper 000: a reflective 400 x 135 mm plate with 12 holes under a 12 MP 6 mm stereo pair at
215 mm, measured from several stations (the plate moves; neighbouring stations share holes).

The plate has thickness: each hole shows its bore on the side away from each camera, a
chamfer at its top rim and burrs at its bottom rim, under a ring of lights (see
measurement.synthetic.plate); ``PlateBuild(thickness_mm=0, chamfer_mm=0)`` is a plate whose
holes are flat openings.

Part frame: plate corner at the origin, X along its length, Z up out of the top face. World
frame: Z = 0 is the plate's top face on its fixture (seen through the holes: a dark floor),
the rig looks down from Z = 215 mm. A station is the part's pose on the fixture (a shift
along X plus a small turn).
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from measurement.calibration.mono import DistortionModel
from measurement.calibration.session import Shot, run_session
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, CameraPose
from measurement.synthetic.cameras import IMX226, RigCamera, make_intrinsics, stereo_pair
from measurement.synthetic.capture import Capture, camera_truth, image_points, shoot
from measurement.synthetic.plate import Bump, PerforatedPlate
from measurement.synthetic.render import Radiance, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.shading import Lighting, Metal, PointLight
from measurement.synthetic.targets import calibration_views, target_surface

PLATE_SIZE = (400.0, 135.0)
HOLE_DIAMETER = 10.0  # of the top rim, where the hole meets the top face
CIRCLE_GRID = TargetSpec("circles", cols=11, rows=8, pitch_mm=10.0, dot_radius_mm=2.5)
# A ring of lights around the rig, above it, and the hall's light as a sky: the plate's top
# face shows broad specular highlights, each hole's bore is lit unevenly around it.
LIGHTING = Lighting(
    tuple(
        PointLight((160.0 * np.cos(a), 160.0 * np.sin(a), 330.0), 4.0)
        for a in np.deg2rad(np.arange(22.5, 360.0, 45.0))
    ),
    sky=0.15,
)
TOP_FACE = Metal(diffuse=0.3, f0=0.55, roughness=0.35)  # rolled aluminium, fine-ground
BORE = Metal(diffuse=0.35, f0=0.5, roughness=0.55)  # drilled or punched: rougher


@dataclass(frozen=True)
class PlateBuild:
    """How the plate is made: its thickness and the 45 degree chamfer at each top rim (the
    bore is narrower than the top rim by twice the chamfer). thickness_mm 0 is a sheet whose
    holes show no bore."""

    thickness_mm: float = 2.0
    chamfer_mm: float = 0.0


def hole_centres() -> np.ndarray:
    """(12, 2) nominal hole centres in the part frame: 2 rows x 6, 65 mm pitch, 55 mm apart."""
    xs = 37.5 + 65.0 * np.arange(6)
    ys = np.array([40.0, 95.0])
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def rig(
    scale: float = 1.0,
    baseline_mm: float = 100.0,
    convergence_deg: float = 20.0,
    psf_sigma_px: float = 0.8,
) -> tuple[RigCamera, RigCamera]:
    intr = make_intrinsics(
        IMX226,
        6.0,
        dist_coeffs=(-0.09, 0.06, 0.0003, -0.0002, -0.01),
        principal_offset_px=(9.0, -6.0),
        scale=scale,
    )
    return stereo_pair(intr, baseline_mm, np.zeros(3), 215.0, convergence_deg, psf_sigma_px)


@dataclass(frozen=True, eq=False)
class PlateFlaws:
    """Nicks in the top rims, exit burrs hanging into the holes at the bottom rims, and dark
    stains on the top face beside the holes. Bumps are (hole, angle rad, angular width rad,
    height mm); stains are centres (K, 2) mm in the part frame."""

    nicks: tuple[Bump, ...]
    burrs: tuple[Bump, ...]
    stains: np.ndarray

    @classmethod
    def random(
        cls, rng: np.random.Generator, n_nicks: int = 8, n_burrs: int = 12, n_stains: int = 6
    ) -> "PlateFlaws":
        def bumps(n: int, height: tuple[float, float]) -> tuple[Bump, ...]:
            return tuple(
                (
                    int(rng.integers(12)),
                    float(rng.uniform(0, 2 * np.pi)),
                    float(rng.uniform(0.15, 0.5)),
                    float(rng.uniform(*height)),
                )
                for _ in range(n)
            )

        nicks, burrs = bumps(n_nicks, (0.1, 0.3)), bumps(n_burrs, (0.1, 0.4))
        holes = hole_centres()[rng.integers(12, size=n_stains)]
        angle = rng.uniform(0, 2 * np.pi, n_stains)
        ring = HOLE_DIAMETER / 2 + rng.uniform(1.0, 3.0, n_stains)
        stains = holes + ring[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        return cls(nicks, burrs, stains)

    @classmethod
    def none(cls) -> "PlateFlaws":
        return cls((), (), np.zeros((0, 2)))


def _top_albedo(flaws: PlateFlaws) -> Callable[[np.ndarray], np.ndarray]:
    """The top face's albedo factor: stains (dark, 0.4 mm) on a faint rolling texture."""
    waves = np.array([[0.9, 0.4, 5.0], [-0.3, 0.95, 7.0], [0.6, -0.8, 11.0]])  # dir, period mm

    def f(xy: np.ndarray) -> np.ndarray:
        k = waves[:, :2] * (2 * np.pi / waves[:, 2:3])
        v = 1.0 + 0.02 * np.sin(xy @ k.T).sum(axis=1)
        for c in flaws.stains:
            near = np.flatnonzero(np.abs(xy - c).max(axis=1) < 2.0)
            v[near] -= 0.35 * np.exp(-((xy[near] - c) ** 2).sum(axis=1) / (2 * 0.4**2))
        return v[:, None]

    return f


def plate_surface(
    R_world_part: np.ndarray,
    t_world_part: np.ndarray,
    flaws: PlateFlaws,
    build: PlateBuild = PlateBuild(),
) -> PerforatedPlate:
    centres = hole_centres()
    bore = np.full(len(centres), HOLE_DIAMETER / 2 - build.chamfer_mm)
    return PerforatedPlate(
        centres,
        bore,
        build.thickness_mm,
        (0, PLATE_SIZE[0], 0, PLATE_SIZE[1]),
        LIGHTING,
        TOP_FACE,
        BORE,
        chamfer_mm=build.chamfer_mm,
        nicks=flaws.nicks,
        burrs=flaws.burrs,
        albedo=_top_albedo(flaws),
        R_world_obj=R_world_part,
        t_world_obj=t_world_part,
    )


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
    build: PlateBuild = PlateBuild(),
) -> Capture:
    R, t = station_pose(index, turn_deg=turn_deg)
    frames, _ = shoot(
        Scene([plate_surface(R, t, flaws, build)], background=(0.02,)), list(cams), sensor, rng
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
            "thickness_mm": build.thickness_mm,
            "chamfer_mm": build.chamfer_mm,
            "holes_part_mm": centres.tolist(),
            "holes_world_mm": world.tolist(),
            "holes_px": {c.role: image_points(c, world) for c in cams},
            "holes_seen_by_both": np.flatnonzero(seen).tolist(),
            "nicks": [list(b) for b in flaws.nicks],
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


def recipe_params(
    cam: RigCamera, stations: int = 3, build: PlateBuild = PlateBuild()
) -> dict[str, object]:
    """hole_array parameters for the plate: its 12 holes (ids 01-12, row by row), its
    section as the drawing gives it, and the stations' priors."""
    holes = [
        {"id": f"{k + 1:02d}", "x": float(x), "y": float(y), "diameter": HOLE_DIAMETER}
        for k, (x, y) in enumerate(hole_centres())
    ]
    return {
        "holes": holes,
        "stations": [station_prior(cam, k) for k in range(stations)],
        "distance_mm": (150.0, 400.0),
        "thickness_mm": build.thickness_mm,
        "chamfer_mm": build.chamfer_mm,
    }


def station_radiances(
    index: int,
    cams: tuple[RigCamera, RigCamera],
    flaws: PlateFlaws,
    turn_deg: float = 0.0,
    supersample: int = 8,
    build: PlateBuild = PlateBuild(),
) -> dict[str, Radiance]:
    """The rendered radiance of station ``index`` per camera role: expose it again and again
    (capture.exposure) for repeated captures of the still part."""
    R, t = station_pose(index, turn_deg=turn_deg)
    scene = Scene([plate_surface(R, t, flaws, build)], background=(0.02,))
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
    return calibrate_from_views(cams, [v.frames for v in captures], "pinhole_k3")


def calibrate_from_views(
    cams: tuple[RigCamera, RigCamera], frames: list[dict[str, np.ndarray]], model: DistortionModel
) -> Calibration:
    """A stereo calibration session over views of CALIBRATION_BOARD (frames by role per
    view), as the rig's Calibration with the second camera's pose and its covariance."""
    shots = {
        c.role: [Shot(f"v{k:02d}", f"{c.role}{k:02d}", v[c.role]) for k, v in enumerate(frames)]
        for c in cams
    }
    sizes = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in cams}
    result = run_session(shots, CALIBRATION_BOARD, model, "stereo", sizes, lambda f, s: None)
    pair = result.stereo[(cams[0].role, cams[1].role)]
    return Calibration(
        {r: c.calibration.intrinsics for r, c in result.cameras.items()},
        {},
        {cams[1].role: CameraPose(cams[0].role, pair.R, pair.t, pair.pose_covariance)},
    )
