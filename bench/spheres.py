"""Paper 003 on two renderers: the coded artefact of 11 spheres 2-3 m from three 20 MP
cameras, tilted 0-30 deg, measured by sphere_target against exact truth, with the exact
calibration and with the rig calibrated from boards rendered by the same renderer (bundle
adjusted, and pairwise from the same views); then a robot path against its log.

Figures (each renderer):
- centre bias (the mean error vector's length) and RMS, exact calibration, against the naive
  method's (the outlines' ellipse centres triangulated, as the paper does), also for the
  spheres 15 deg or more off camera c1's axis;
- sphere-to-sphere length errors, VDI/VDE 2634-1 style: 7 lengths (spread from the
  shortest to the longest pair) at 3 poses;
- the TCP's position and orientation error (95th percentile) with 6+ spheres seen, and
  whether fewer are flagged "degraded";
- coverage: the share of the TCP's stated components (x, y, z and the three angles) whose
  truth lies within 2u;
- time per image set (the measurement's stages) and per path job.
"""

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydantic import TypeAdapter
from scipy.spatial.transform import Rotation

from bench.sphere_cells import (
    RobotPath,
    SphereCell,
    bench_poses,
    calibration_report,
    degraded_poses,
    mitsuba_cell,
    own_cell,
    path,
)
from measurement.camera import Calibration, RigSolution
from measurement.errors import MeasurementError
from measurement.fitting import ellipse_from_conic, fit_ellipse_direct
from measurement.geometry import triangulate
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputFile, InputImage
from measurement.pipelines.inputs import posed_cameras
from measurement.progress import StageClock
from measurement.spheres.calibration_share import rig_covariance
from measurement.spheres.measure import STAGES, SetResult, measure_set
from measurement.spheres.recipe import SphereTargetParams
from measurement.synthetic.cameras import true_calibration

PIPE = get_pipeline("sphere_target")
GOALS = {"bias": 0.005, "rms": 0.02, "naive_bias": 0.05, "length": 0.05, "tcp": 0.2, "deg": 0.03}
PAPER_GOAL_MM = 0.4
ROLES = ("c1", "c2", "c3")


def _params(cell: SphereCell, tool: np.ndarray, path_job: bool = False) -> SphereTargetParams:
    art = cell.artefact
    spheres = [
        {"id": str(i + 1), "x": c[0], "y": c[1], "z": c[2], "diameter": d}
        for i, (c, d) in enumerate(zip(art.centres.tolist(), art.diameters.tolist(), strict=True))
    ]
    return TypeAdapter(SphereTargetParams).validate_python(
        {"spheres": spheres, "tool_offset_mm": tool[:3, 3].tolist(), "path": path_job}
    )


def _exact(cell: SphereCell) -> Calibration:
    return true_calibration(cell.cameras, RigSolution("bundle", 0.0, 0.0))


@dataclass
class Errors:
    """Per calibration: TCP position errors (n, 3) mm and angle errors (n,) deg, coverage
    counts, the measured sets' stage times; per sphere the centre errors (exact only)."""

    tcp: list[np.ndarray] = field(default_factory=list)
    deg: list[float] = field(default_factory=list)
    within: int = 0
    stated: int = 0
    ms: list[float] = field(default_factory=list)
    lengths: list[np.ndarray] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    degraded: int = 0


def _measure(
    frames: Mapping[str, np.ndarray], cal: Calibration, params: SphereTargetParams
) -> tuple[SetResult, float]:
    cameras = dict(zip(ROLES, posed_cameras(cal, ROLES), strict=True))
    clock = StageClock(lambda f, s: None, [f"s.{x}" for x in STAGES])
    res = measure_set(frames, cameras, params, rig_covariance(cal, ROLES), clock, "s")
    return res, float(sum(clock.ms.values()))


def _ellipse_centre(points: np.ndarray) -> np.ndarray:
    conic = fit_ellipse_direct(points)
    return conic.origin + conic.scale * ellipse_from_conic(conic.coefficients)[:2]


def _naive_centres(res: SetResult, cal: Calibration) -> np.ndarray:
    """The used spheres' centres from their outlines' ellipse centres, triangulated."""
    cameras = dict(zip(ROLES, posed_cameras(cal, ROLES), strict=True))
    out = []
    for _, sphere in res.identified():
        cones = sphere.cones
        roles = list(cones)
        px = [_ellipse_centre(cones[r].points)[None] for r in roles]
        out.append(triangulate(px, [cameras[r] for r in roles], sigma_px=0.05).points[0])
    return np.array(out)


def _truth_rig(
    cell: SphereCell, truth: dict, tool: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True centres (11, 3), TCP position (3,) and R_rig_tcp in the rig (c1) frame."""
    ref = cell.cameras[0]
    centres = ref.world_to_cam(np.asarray(truth["centres_world_mm"]))
    R, t = np.asarray(truth["R_world_artefact"]), np.asarray(truth["t_world_artefact"])
    p = ref.world_to_cam((R @ tool[:3, 3] + t)[None])[0]
    return centres, p, ref.R_world_cam.T @ R @ tool[:3, :3]


def _score(
    res: SetResult, errors: Errors, truth: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> None:
    _, p_true, R_true = truth
    tcp = res.pose.tcp
    e = tcp[:3] - p_true
    turn = Rotation.from_euler("xyz", tcp[3:], degrees=True) * Rotation.from_matrix(R_true).inv()
    errors.tcp.append(e)
    errors.deg.append(float(np.rad2deg(turn.magnitude())))
    true_angles = Rotation.from_matrix(R_true).as_euler("xyz", degrees=True)
    d_ang = (tcp[3:] - true_angles + 180) % 360 - 180
    u = np.sqrt(np.diag(res.pose.tcp_covariance))
    errors.within += int(np.sum(np.abs(np.r_[e, d_ang]) <= 2 * u))
    errors.stated += 6
    errors.degraded += any(w.startswith("degraded") for w in res.warnings)


def _length_pairs(cell: SphereCell) -> list[tuple[int, int]]:
    """7 sphere pairs whose lengths spread from the shortest to the longest."""
    c = cell.artefact.centres
    pairs = [(i, j) for i in range(len(c)) for j in range(i + 1, len(c))]
    lengths = np.array([np.linalg.norm(c[i] - c[j]) for i, j in pairs])
    order = np.argsort(lengths)
    return [pairs[order[round(q * (len(order) - 1))]] for q in np.linspace(0, 1, 7)]


def _lengths(res: SetResult, chosen: list[tuple[int, int]]) -> np.ndarray:
    """The chosen pairs' length errors (those measured)."""
    idx = [k for k, _ in res.identified()]
    lookup = {
        (min(idx[a], idx[b]), max(idx[a], idx[b])): k for k, (a, b) in enumerate(res.pose.pairs)
    }
    return np.array([res.pose.length_errors[lookup[p]] for p in chosen if p in lookup])


def _bias(e: np.ndarray) -> float:
    """The mean error vector's length (N, 3) mm."""
    return float(np.linalg.norm(e.mean(axis=0)))


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _p95(values: Sequence[float]) -> float:
    return float(np.percentile(values, 95)) if len(values) else float("nan")


def _renderer(
    cell: SphereCell, poses: int, degraded: int, seed: int
) -> tuple[dict[str, str], Calibration]:
    """The renderer's column of the table, and its rig's bundle-adjusted calibration."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    session = cell.calibrate()
    print(f"({cell.name}: boards and calibration {time.perf_counter() - t0:.0f} s)")
    print(calibration_report(session, cell.cameras))
    cals = {
        "exact": _exact(cell),
        "bundle": session.rig_calibration(),
        "pairwise": session.rig_calibration(pairwise=True),
    }
    tool = np.eye(4)
    tool[:3, 3] = (0.0, 0.0, -150.0)
    params = _params(cell, tool)
    chosen = _length_pairs(cell)
    errors = {k: Errors() for k in cals}
    centre_err, naive_err, off_axis, radial_dirs = [], [], [], []
    for k, (R, t) in enumerate(bench_poses(poses, rng, cell.artefact, cell.cameras)):
        frames, truth = cell.capture(R, t, 1000 + k)
        centres, p_true, R_true = _truth_rig(cell, truth, tool)
        for name, cal in cals.items():
            try:
                res, ms = _measure(frames, cal, params)
            except MeasurementError as exc:
                errors[name].refused.append(str(exc))
                continue
            _score(res, errors[name], (centres, p_true, R_true))
            errors[name].ms.append(ms)
            if k < 3:
                errors[name].lengths.append(_lengths(res, chosen))
            if name == "exact":
                found = res.identified()
                truth_used = centres[[k for k, _ in found]]
                centre_err += list(np.array([s.centre for _, s in found]) - truth_used)
                naive_err += list(_naive_centres(res, cal) - truth_used)
                cos = truth_used[:, 2] / np.linalg.norm(truth_used, axis=1)
                off_axis += list(np.degrees(np.arccos(cos)))
                across = truth_used * [1.0, 1.0, 0.0]  # away from c1's axis
                radial_dirs += list(across / np.linalg.norm(across, axis=1, keepdims=True))
    flagged, few = 0, 0
    for k, (R, t) in enumerate(
        degraded_poses(degraded, rng, (3, 5), art=cell.artefact, cameras=cell.cameras)
    ):
        frames, truth = cell.capture(R, t, 5000 + k)
        try:
            res, _ = _measure(frames, cals["exact"], params)
        except MeasurementError:
            continue
        few += 1
        flagged += any(w.startswith("degraded") for w in res.warnings)
    ce, ne, off = np.array(centre_err), np.array(naive_err), np.array(off_axis)
    radial = np.array(radial_dirs)
    wide = off >= 15
    col = {
        "centre bias / RMS, exact calibration": f"{_bias(ce):.4f} / {_rms(ce):.4f} mm",
        "naive (ellipse centres): bias / RMS": f"{_bias(ne):.3f} / {_rms(ne):.3f} mm",
        "radial bias (off c1's axis): CellGauge / naive": (
            f"{np.mean(np.sum(ce * radial, 1)):+.4f} / {np.mean(np.sum(ne * radial, 1)):+.3f} mm"
        ),
        "bias >= 15 deg off-axis: CellGauge / naive": (
            f"{_bias(ce[wide]):.4f} / {_bias(ne[wide]):.3f} mm ({wide.sum()} spheres)"
            if wide.any()
            else "no sphere that far off-axis"
        ),
    }
    for name in ("exact", "bundle", "pairwise"):
        e = errors[name]
        lengths = np.concatenate(e.lengths) if e.lengths else np.array([np.nan])
        tcp = np.linalg.norm(np.array(e.tcp), axis=1) if e.tcp else np.array([np.nan])
        col[f"length error RMS (7 x 3), {name}"] = f"{np.sqrt(np.nanmean(lengths**2)):.4f} mm"
        col[f"TCP position p95, {name}"] = f"{_p95(list(tcp)):.3f} mm"
        col[f"TCP orientation p95, {name}"] = f"{_p95(e.deg):.4f} deg"
        col[f"truth within 2u, {name}"] = f"{100 * e.within / max(e.stated, 1):.0f} %"
        if e.refused:
            col[f"refused, {name}"] = f"{len(e.refused)}: {e.refused[0][:60]}"
    col["3-5 spheres seen: flagged degraded"] = f"{flagged} of {few}"
    col["time per image set (median)"] = f"{np.median(errors['exact'].ms):.0f} ms"
    col["render per triplet (median)"] = f"{np.median(cell.render_s):.1f} s"
    return col, cals["bundle"]


def _path_job(cell: SphereCell, robot: RobotPath, cal: Calibration) -> tuple[dict[str, str], float]:
    """The path's stops as one job (the rig's calibration from rendered boards): measured
    per-stop errors against the truth."""
    images = []
    for k, (R, t) in enumerate(robot.poses):
        frames, _ = cell.capture(R, t, 9000 + k)
        images += [
            InputImage.of(r, f"{r}_{k}.png", frames[r], k, float(robot.t_image_s[k])) for r in ROLES
        ]
    rows = ["t,x,y,z,qw,qx,qy,qz"] + [",".join(f"{v:.6f}" for v in row) for row in robot.log]
    log = InputFile.of("robot_log", "log.csv", "\n".join(rows).encode())
    params = _params(cell, robot.T_art_tcp, path_job=True)
    t0 = time.perf_counter()
    res = PIPE.run(images, cal, params, lambda f, s: None, (log,))
    ms = (time.perf_counter() - t0) * 1000
    f = {x.name: x for x in res.features}
    true_d, true_deg = robot.path_error()
    measured = np.array(
        [
            [f[f"stop_{k}.position_error"].details[f"d{a}"] for a in "xyz"]
            for k in range(len(robot.poses))
        ]
    )
    # the fitted base frame absorbs what all stops share: compare what is left of both
    gap = (measured - measured.mean(0)) - (true_d - true_d.mean(0))
    attained = robot.tcp_attained[:, :3, 3]
    rp_true = []
    for j in np.unique(robot.pose_ids):
        a = attained[robot.pose_ids == j]
        dist = np.linalg.norm(a - a.mean(0), axis=1)
        if len(a) > 1:
            rp_true.append(dist.mean() + 3 * dist.std(ddof=1))
    rp = f.get("iso9283.RP_l")
    return {
        "path: stops": f"{len(robot.poses)}",
        "path: per-stop error vs truth (RMS, common part removed)": f"{_rms(gap):.3f} mm",
        "path: RP_l measured / true (worst pose)": (
            f"{rp.value:.3f} / {max(rp_true):.3f} mm"
            if rp is not None and rp.value is not None and rp_true
            else "n/a"
        ),
        "path: true orientation error max": f"{true_deg.max():.4f} deg",
        "path: time per job (measurement, whole)": (
            f"{ms / 1000:.1f} s ({ms / len(robot.poses):.0f} ms a stop)"
        ),
    }, ms


def main(quick: bool) -> None:
    poses, degraded = (4, 2) if quick else (12, 4)
    # a path of 100 stops on the own renderer; Mitsuba's 30 s a triplet allow 12
    paths = ((3, 2), (3, 2)) if quick else ((10, 10), (4, 3))
    print(
        f"Paper 003 sphere target: {poses} poses per renderer (2-3 m, 0-30 deg), "
        f"{degraded} with 3-5 spheres seen, paths of "
        + " and ".join(f"{n} x {r}" for n, r in paths)
        + " stops"
    )
    cells = [own_cell()]
    try:
        cells.append(mitsuba_cell())
    except ImportError as exc:
        print(f"(Mitsuba not installed, second renderer skipped: {exc})")
    columns = []
    for k, cell in enumerate(cells):
        col, bundle = _renderer(cell, poses, degraded, 7 + k)
        stops, repeats = paths[k]
        robot = path(
            stops,
            np.random.default_rng(11 + k),
            "line",
            repeats,
            art=cell.artefact,
            cameras=cell.cameras,
        )
        extra, _ = _path_job(cell, robot, bundle)
        columns.append(col | extra)
    rows = list(columns[0])
    names = [c.name for c in cells]
    print(f"\n| | {' | '.join(names)} |")
    print("|---|" + "---|" * len(names))
    for r in rows:
        print(f"| {r} | {' | '.join(c.get(r, '') for c in columns)} |")
    print(
        f"\nGoals: centre bias <= {GOALS['bias']} mm, RMS <= {GOALS['rms']} mm (exact "
        f"calibration); naive bias >= {GOALS['naive_bias']} mm shows; lengths <= "
        f"{GOALS['length']} mm RMS; TCP <= {GOALS['tcp']} mm and <= {GOALS['deg']} deg (95 %); "
        f"coverage 90-98 %; the paper's goal: {PAPER_GOAL_MM} mm."
    )
