"""Paper 000 on two renderers: the 12-hole plate stitched from 3 stations, against exact
truth, side by side with the plain OpenCV detector, then (own renderer) circle-grid pitches,
repeatability, flaws, the paper's detector comparison and speed per stage (2 cores).

The plate is 2 mm thick: each hole shows its bore on the side away from each camera, exit
burrs at its bottom rim, nicks in its top rim and stains beside it, under a ring of lights.
- own renderer (measurement.synthetic.render): the paper's lenses with their distortion;
- Mitsuba 3 (measurement.synthetic.pathtraced), a path tracer nobody here wrote: the same
  scene with light bounced inside the holes, distortion-free lenses, its own pixel filter.
Each rig is calibrated from chessboard views rendered by the same renderer, through a stereo
calibration session (never the truth). Mitsuba's renders are kept in data/bench-cache/.
Full scale is the paper's 2 x 4000 x 3000; --quick runs at quarter scale with fewer views.
"""

import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import TypeAdapter

from bench.cache import cached_radiance
from measurement.camera import Calibration
from measurement.geometry import rigid_transform
from measurement.holes.baselines import hough_holes, kmedoid_holes, threshold_holes
from measurement.holes.extract import EdgeEnhancement, RegionLimits, extract_holes
from measurement.holes.stereo import StereoPair, match_holes, triangulate_holes
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, PipelineResult
from measurement.synthetic import pathtraced
from measurement.synthetic.cameras import RigCamera, true_calibration
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import hole_plate
from measurement.synthetic.render import Radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import random_board_pose

SENSOR = SensorModel(noise_sigma_dn=2.0)
PAPER = {"pitch_mean": 0.0068, "pitch_std": 0.0023, "local_ms": 300.0, "part_ms": 800.0}
LIMITS = {"pitch_mean": 0.002, "pitch_std": 0.001, "repeat": 0.01, "flaw": 0.01}
GOALS = {"flatness": 0.01, "rms": 0.03, "diameter": 0.01, "baseline": 5.0, "within": (0.9, 0.98)}
TURNS = (1.2, -0.8, 0.5)
BOARD_DEPTH = 2  # path depth of the board renders: a flat print has no interreflections
FLOOR_MM = -60.0  # the floor below the plate in the Mitsuba scene (world Z)
PIPE = get_pipeline("hole_array")
NOMINAL = np.column_stack([hole_plate.hole_centres(), np.zeros(12)])


@dataclass
class Cell:
    """A rendered cell: its rig, the calibration computed from its rendered boards, the exact
    one, and each station's radiance per camera."""

    name: str
    cams: tuple[RigCamera, RigCamera]
    calibration: Calibration
    truth: Calibration
    stations: dict[int, dict[str, Radiance]]

    def frames(self, seed: int, stations: tuple[int, ...] = (0, 1, 2)) -> list[InputImage]:
        rng = np.random.default_rng(seed)
        return [
            InputImage.of(role, f"s{k}_{role}", exposure(rad, SENSOR, rng), k)
            for k in stations
            for role, rad in self.stations[k].items()
        ]

    def run(self, seed: int, stations: tuple[int, ...] = (0, 1, 2)) -> PipelineResult:
        params = TypeAdapter(PIPE.params_type).validate_python(
            hole_plate.recipe_params(self.cams[0])
        )
        return PIPE.run(self.frames(seed, stations), self.calibration, params, lambda f, s: None)


def own_cell(scale: float, views: int) -> Cell:
    cams = hole_plate.rig(scale)
    calibration = hole_plate.calibrate_rig(cams, views, SENSOR, np.random.default_rng(11))
    flaws = hole_plate.PlateFlaws.random(np.random.default_rng(12))
    stations = {k: hole_plate.station_radiances(k, cams, flaws, TURNS[k]) for k in range(3)}
    return Cell("own renderer", cams, calibration, true_calibration(cams), stations)


def mitsuba_cell(scale: float, views: int, spp: int) -> Cell:
    mi = pathtraced.load()
    left, right = (pathtraced.undistorted(c) for c in hole_plate.rig(scale))
    cams = (left, right)
    rng = np.random.default_rng(11)
    board = hole_plate.CALIBRATION_BOARD
    frames = []
    for k in range(views):
        R, t = random_board_pose(board, list(cams), rng)
        rads = {
            c.role: cached_radiance(
                {
                    "name": "mitsuba-board",
                    "board": board,
                    "spp": spp,
                    "max_depth": BOARD_DEPTH,
                    "seed": k,
                    "R": R,
                    "t": t,
                    "cam": c,
                },
                lambda c=c, R=R, t=t, k=k: pathtraced.render(
                    mi,
                    pathtraced.board_shapes(mi, [pathtraced.Board(board, R, t)], c),
                    c,
                    spp,
                    BOARD_DEPTH,
                    k,
                ),
            )
            for c in cams
        }
        frames.append({role: exposure(r, SENSOR, rng) for role, r in rads.items()})
    calibration = hole_plate.calibrate_from_views(cams, frames, "pinhole")
    flaws = hole_plate.PlateFlaws.random(np.random.default_rng(12))
    stations = {}
    for k in range(3):
        R, t = hole_plate.station_pose(k, turn_deg=TURNS[k])
        plate = hole_plate.plate_surface(R, t, flaws)
        stations[k] = {
            c.role: cached_radiance(
                {
                    "name": "mitsuba-plate",
                    "spp": spp,
                    "cam": c,
                    "station": k,
                    "turn": TURNS[k],
                    "flaws": flaws,
                    "build": hole_plate.PlateBuild(),
                    "floor_mm": FLOOR_MM,
                    "materials": (hole_plate.LIGHTING, hole_plate.TOP_FACE, hole_plate.BORE),
                },
                lambda c=c, plate=plate: pathtraced.render(
                    mi,
                    {
                        **pathtraced.plate_shapes(mi, plate),
                        **pathtraced.lights(mi, plate.lighting),
                        "floor": pathtraced.floor(mi, FLOOR_MM),
                    },
                    c,
                    spp,
                ),
            )
            for c in cams
        }
    return Cell("Mitsuba 3", cams, calibration, true_calibration(cams), stations)


def _verdict(ok: bool) -> str:
    return "ok" if ok else "FAIL"


def _truth_ref(cell: Cell, station: int) -> np.ndarray:
    """Exact hole centres (12, 3) of a station in the reference camera's frame."""
    R, t = hole_plate.station_pose(station, turn_deg=TURNS[station])
    return cell.cams[0].world_to_cam(NOMINAL @ R.T + t)


def _calibration_against_truth(cell: Cell) -> str:
    """The computed calibration's worst errors in units of its own stated sigmas."""
    cal, truth = cell.calibration, cell.truth
    role = next(iter(cal.poses))
    pose, true_pose = cal.poses[role], truth.poses[role]
    rvec = [cv2.Rodrigues(p.R_cam_ref)[0].ravel() for p in (pose, true_pose)]
    err = np.r_[rvec[0] - rvec[1], pose.t_cam_ref - true_pose.t_cam_ref]
    z = err / np.sqrt(np.diag(pose.covariance)[:6])
    worst = []
    for r, cam in cal.cameras.items():
        names = cam.covariance_params
        zc = (cam.parameters(names) - truth.camera(r).parameters(names)) / np.sqrt(
            np.diag(cam.covariance)
        )
        worst.append(np.abs(zc).max())
    return (
        f"baseline off by {1e3 * np.linalg.norm(err[3:]):.1f} um ({np.abs(z[3:]).max():.1f} "
        f"sigma), rotation {np.abs(z[:3]).max():.1f} sigma, intrinsics within "
        f"{max(worst):.1f} sigma"
    )


@dataclass
class Figures:
    """One cell's figures against truth."""

    rms: float  # 3-D RMS of the stitched holes in the part frame, mm
    flatness: float  # of the flat plate's hole centres, mean over captures, mm
    diameter_bias: float  # mean measured - true top-rim diameter, mm
    within_2u: float  # fraction of coordinates whose error lies within 2 stated u
    z_rms: float  # RMS of error / stated u
    birge: dict[str, float]  # pooled Birge ratios of the job's own checks
    station_rms: float  # per station: holes after a rigid fit to truth, RMS mm
    baseline_rms: float  # the same for threshold + fitEllipse
    repeat: float  # max 3-D deviation of a hole from its mean over the captures, mm
    runs: list[PipelineResult]


def _or_nan(value: float | None) -> float:
    """NaN for what was not measured, so arrays of results stay float."""
    return np.nan if value is None else value


def _positions(result: PipelineResult) -> tuple[np.ndarray, np.ndarray]:
    v = {f.name: f for f in result.features}
    names = [[f"hole_{k:02d}.{a}" for a in "xyz"] for k in range(1, 13)]
    return (
        np.array([[_or_nan(v[n].value) for n in row] for row in names]),
        np.array([[_or_nan(v[n].uncertainty) for n in row] for row in names]),
    )


def _pooled_birge(result: PipelineResult) -> dict[str, float]:
    """The job's checks pooled over its stations (each station's ratio weighted by its
    degrees of freedom: holes, or 3 per shared hole less 6)."""
    chi2: dict[str, float] = {}
    dof: dict[str, float] = {}
    for f in result.features:
        if not f.name.startswith("station_"):
            continue
        for check in ("reprojection", "radius", "stitch"):
            ratio = f.details.get(f"{check}_birge_ratio")
            if ratio is None:
                continue
            n = (
                3 * len(str(f.details["shared_holes"]).split()) - 6
                if check == "stitch"
                else _or_nan(f.value)
            )
            chi2[check] = chi2.get(check, 0.0) + float(ratio) ** 2 * n
            dof[check] = dof.get(check, 0.0) + n
    return {k: float(np.sqrt(chi2[k] / dof[k])) for k in chi2}


def _local_rms(cell: Cell, detect: Callable, seed: int) -> float:
    """RMS (mm) of each station's holes from detect(frame, camera) -> holes, matched and
    triangulated, after a rigid fit to the truth (the paper's ICP to ATOS)."""
    pair = StereoPair.of(
        *((cell.calibration.camera(c.role), *cell.calibration.pose(c.role)) for c in cell.cams)
    )
    # baselines' centres are off by pixels, more at higher resolution: pair within 5 px per
    # 1000 px of width, so that their error shows as error, not as holes missed
    tolerance = 5.0 * cell.cams[0].intrinsics.width / 1000
    squares = []
    for k in range(3):
        rng = np.random.default_rng(seed + k)
        views = [
            detect(exposure(cell.stations[k][c.role], SENSOR, rng), cell.calibration.camera(c.role))
            for c in cell.cams
        ]
        m = match_holes(
            pair, *views, np.array([hole_plate.HOLE_DIAMETER]), (150.0, 400.0), tolerance
        )
        if len(m.pairs) < 3:
            continue
        centres = triangulate_holes(pair, *views, m).centres
        truth = _truth_ref(cell, k)
        nearest = np.argmin(np.linalg.norm(centres[:, None] - truth[None], axis=2), axis=1)
        squares.append(np.sum(rigid_transform(centres, truth[nearest]).residuals ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(squares)))) if squares else float("nan")


def _station_rms(cell: Cell, seed: int) -> float:
    """RMS (mm) of each station's holes measured by the pipeline alone (one station, its
    part frame a best fit to nominal: the truth up to a rigid motion)."""
    squares = []
    for k in range(3):
        positions, _ = _positions(cell.run(seed + k, (k,)))
        ok = np.isfinite(positions).all(axis=1)
        squares.append(np.sum((positions[ok] - NOMINAL[ok]) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(squares))))


def evaluate(cell: Cell, captures: int) -> Figures:
    runs = [cell.run(200 + 10 * n) for n in range(captures)]
    stacked = [_positions(r) for r in runs]
    p = np.array([s[0] for s in stacked])
    u = np.array([s[1] for s in stacked])
    err = p - NOMINAL
    z = err / u
    values = [{f.name: _or_nan(f.value) for f in r.features} for r in runs]
    diameters = np.array([[v[f"hole_{k:02d}.diameter"] for k in range(1, 13)] for v in values])
    limits = RegionLimits.for_diameters(
        np.array([hole_plate.HOLE_DIAMETER]),
        cell.cams[0].intrinsics.camera_matrix[0, 0],
        (150, 400),
    )
    return Figures(
        rms=float(np.sqrt(np.mean(np.sum(err**2, axis=2)))),
        flatness=float(np.mean([v["flatness"] for v in values])),
        diameter_bias=float(np.mean(diameters - hole_plate.HOLE_DIAMETER)),
        within_2u=float(np.mean(np.abs(z) <= 2)),
        z_rms=float(np.sqrt(np.mean(z**2))),
        birge=_pooled_birge(runs[0]),
        station_rms=_station_rms(cell, 300),
        baseline_rms=_local_rms(
            cell, lambda f, cam: threshold_holes(f, cam, limits, EdgeEnhancement()), 300
        ),
        repeat=float(np.linalg.norm(p - p.mean(axis=0), axis=2).max()),
        runs=runs,
    )


def _side_by_side(cells: list[Cell], figures: list[Figures]) -> None:
    names = [c.name for c in cells]
    print(
        f"\n12-hole plate, 2 mm thick, 3 stations stitched ({len(figures[0].runs)} captures each)"
    )
    print(f"{'':44}" + "".join(f"{n:>16}" for n in names) + f"{'goal':>12}{'paper':>9}")

    def row(label: str, values: list[str], goal: str, paper: str = "-") -> None:
        print(f"{label:44}" + "".join(f"{v:>16}" for v in values) + f"{goal:>12}{paper:>9}")

    row("calibration vs truth", ["(below)"] * len(cells), "-")
    row(
        "3D position RMS vs truth, mm",
        [f"{f.rms:.4f}" for f in figures],
        f"<= {GOALS['rms']}",
        "< 0.1",
    )
    row(
        "flatness (a flat plate), mm",
        [f"{f.flatness:.4f}" for f in figures],
        f"<= {GOALS['flatness']}",
    )
    row(
        "diameter bias (top rim), mm",
        [f"{f.diameter_bias:+.4f}" for f in figures],
        f"<= {GOALS['diameter']}",
    )
    row(
        "per station, RMS after rigid fit, mm",
        [f"{f.station_rms:.4f}" for f in figures],
        "-",
        "< 0.1",
    )
    row("  threshold + fitEllipse, mm", [f"{f.baseline_rms:.4f}" for f in figures], "-")
    row(
        "  baseline / pipeline",
        [f"{f.baseline_rms / f.station_rms:.1f}x" for f in figures],
        f">= {GOALS['baseline']:.0f}x",
    )
    lo, hi = GOALS["within"]
    row("truth within 2u", [f"{f.within_2u:.0%}" for f in figures], f"{lo:.0%}-{hi:.0%}")
    row("error / stated u, RMS", [f"{f.z_rms:.2f}" for f in figures], "~1")
    for check in ("reprojection", "radius", "stitch"):
        row(
            f"Birge ratio of the job's {check} residuals",
            [f"{f.birge.get(check, float('nan')):.2f}" for f in figures],
            "~1",
        )
    row(
        "repeatability, max 3D deviation, mm",
        [f"{f.repeat:.4f}" for f in figures],
        f"<= {LIMITS['repeat']}",
        "< 0.03",
    )
    verdicts = []
    for f in figures:
        ok = (
            f.rms <= GOALS["rms"]
            and f.flatness <= GOALS["flatness"]
            and abs(f.diameter_bias) <= GOALS["diameter"]
            and f.baseline_rms >= GOALS["baseline"] * f.station_rms
            and lo <= f.within_2u <= hi
        )
        verdicts.append(_verdict(ok))
    row("all goals", verdicts, "")
    for c in cells:
        print(f"  {c.name}: calibration from its rendered boards: {_calibration_against_truth(c)}")


def main(quick: bool) -> None:
    scale, views, captures = (0.25, 8, 3) if quick else (1.0, 15, 5)
    spp = 16
    w, h = round(4000 * scale), round(3000 * scale)
    print(f"Paper 000 hole array, 2 x {w}x{h}; Mitsuba at {spp} samples per pixel")
    t0 = time.perf_counter()
    cells = [own_cell(scale, views)]
    print(f"(own renderer: rendering and calibration {time.perf_counter() - t0:.0f} s)")
    try:
        t0 = time.perf_counter()
        cells.append(mitsuba_cell(scale, min(views, 12), spp))
        print(f"(Mitsuba: rendering or cache, and calibration {time.perf_counter() - t0:.0f} s)")
    except ImportError as exc:
        print(
            f"(Mitsuba not installed, second renderer skipped: {exc}; "
            "pip install -e '.[validation]')"
        )
    figures = [evaluate(c, captures) for c in cells]
    _side_by_side(cells, figures)
    own = cells[0]
    _circle_grid(own)
    _flaws(own)
    _detectors(own)
    _speed(own, figures[0].runs)


def _circle_grid(cell: Cell) -> None:
    """The 10 mm circle-grid artefact (own renderer): neighbour pitches."""
    cal, cams = cell.calibration, cell.cams
    pair = StereoPair.of(*((cal.camera(c.role), *cal.pose(c.role)) for c in cams))
    grid = hole_plate.circle_grid_capture(cams, SENSOR, np.random.default_rng(5))
    f_px = cams[0].intrinsics.camera_matrix[0, 0]
    lim5 = RegionLimits.for_diameters(np.array([5.0]), f_px, (150, 400))
    dots = [
        extract_holes(grid.frames[c.role], cal.camera(c.role), lim5, EdgeEnhancement()).holes
        for c in cams
    ]
    m = match_holes(pair, *dots, np.array([5.0]), (150.0, 400.0), 2.0)
    c = triangulate_holes(pair, *dots, m).centres
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    err = d[np.triu(np.abs(d - 10.0) < 1.0, 1)] - 10.0
    print(f"\n10 mm circle grid (own renderer): {len(m.pairs)} dots, {err.size} neighbour pitches")
    print(f"{'':24}{'measured':>10}{'limit':>8}{'paper':>8}")
    for name, value, key in (
        ("mean error mm", abs(err.mean()), "pitch_mean"),
        ("std mm", err.std(), "pitch_std"),
    ):
        print(
            f"{name:24}{value:10.5f}{LIMITS[key]:8.3f}{PAPER[key]:8.4f}  "
            f"{_verdict(value <= LIMITS[key])}"
        )


def _flaws(cell: Cell) -> None:
    """Station 1 alone, with and without nicks, burrs and stains (own renderer)."""
    clean = hole_plate.station_radiances(1, cell.cams, hole_plate.PlateFlaws.none(), TURNS[1])
    flawed = _positions(cell.run(7, (1,)))[0]
    bare = Cell(cell.name, cell.cams, cell.calibration, cell.truth, {1: clean})
    shift = np.nanmax(np.linalg.norm(flawed - _positions(bare.run(7, (1,)))[0], axis=1))
    print(
        f"\nflaws (nicks, exit burrs, stains) move a centre by, max: {shift:.4f} mm "
        f"(limit {LIMITS['flaw']})  {_verdict(shift <= LIMITS['flaw'])}"
    )


def _detectors(cell: Cell) -> None:
    """The paper's Fig. 13 comparison and the plain OpenCV detector, each station's holes
    after a rigid fit to truth (own renderer, same frames)."""
    f_px = cell.cams[0].intrinsics.camera_matrix[0, 0]
    lim10 = RegionLimits.for_diameters(np.array([10.0]), f_px, (150, 400))
    edge = EdgeEnhancement()
    detectors = {
        "threshold + fitEllipse": lambda f, cam: threshold_holes(f, cam, lim10, edge),
        "circular Hough": lambda f, cam: hough_holes(f, cam, lim10, edge),
        "k-medoids": lambda f, cam: kmedoid_holes(f, cam, lim10, edge, np.random.default_rng(0)),
        "edge enhancement (stage 10)": lambda f, cam: extract_holes(f, cam, lim10, edge).holes,
    }
    print("\nDetectors on the same frames (own renderer; local stereo, rigid fit to truth)")
    print(f"{'detector':30}{'3D error RMS mm':>17}{'ms / image':>12}")
    for name, detect in detectors.items():
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rms = _local_rms(cell, detect, 400)
        ms = (time.perf_counter() - start) * 1e3 / 6
        print(f"{name:30}{rms:17.4f}{ms:12.0f}")
    print(f"{'hole_array (top rims)':30}{_station_rms(cell, 400):17.4f}")


def _speed(cell: Cell, runs: list[PipelineResult]) -> None:
    print(
        "\nSpeed (own renderer, median over the captures, 2 cores; the paper's times include "
        "capture)"
    )
    stages = [r.stage_ms for r in runs]
    med = {k: statistics.median(s[k] for s in stages) for k in stages[0]}
    print(f"{'stage':28}{'ms':>8}")
    for k, v in med.items():
        print(f"{k:28}{v:8.1f}")
    local = statistics.median(
        sum(s[f"station{k}.{x}"] for x in ("extract", "stereo", "rims", "identify"))
        for s in stages
        for k in range(3)
    )
    total = statistics.median(sum(s.values()) for s in stages)
    _, png = cv2.imencode(".png", cell.frames(1, (1,))[0].pixels())
    decode = []
    for _ in range(5):
        start = time.perf_counter()
        cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
        cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
        decode.append((time.perf_counter() - start) * 1e3)
    print(
        f"{'local measurement (2 images -> 3D)':36}{local:8.1f} ms  limit 300  paper 300 "
        f"(ratio {local / PAPER['local_ms']:.2f})  {_verdict(local <= 300)}"
    )
    print(
        f"{'full stitched part (3 stations)':36}{total:8.1f} ms  limit 800  paper 800 "
        f"(ratio {total / PAPER['part_ms']:.2f})  {_verdict(total <= 800)}"
    )
    print(f"{'decoding 2 PNG frames (separate)':36}{statistics.median(decode):8.1f} ms")
