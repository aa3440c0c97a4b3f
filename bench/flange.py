"""Paper 002 on two renderers: the flange's docking interface, 200 and 300 mm rings at 1-3 m
tilted 0-45 deg, measured by the CellGauge method (the ring as a 3D circle fitted to both
views' subpixel edges) and by the paper's (rectify, SGBM, RANSAC plane through the contour's
points, the centroid's ray) on the same pairs, against exact truth; each rig calibrated from
boards rendered by its own renderer (bench.flange_cells). Then, own renderer: the arm across
the ring, a ring-coloured plate beside it, light uneven between the cameras, and the time per
pair at 1280 x 960 (2 cores).

Figures: the normal's error (angle between measured and true normals), 95th percentile, in
the issue's bands; the centre's error (mm) and the range's (% of the range), 95th
percentile; coverage: the share of the stated features (centre x y z, range, the normal's
two angles, diameter) whose truth lies within 2u.
"""

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import TypeAdapter

from bench.flange_cells import FlangeCell, mitsuba_cell, own_cell
from measurement.flange.pose import normal_angles, normal_of_angles
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, PipelineResult
from measurement.synthetic.cells.flange import FlangeSpec

PIPE = get_pipeline("flange_pose")
COLOURS = {"hsv_lower": [170, 100, 60], "hsv_upper": [15, 255, 255]}
GOALS = {"frontal": 0.5, "band": 0.3, "steep": 0.1, "centre": 1.0, "range": 0.1, "ms": 150.0}
PAPER = {"normal": "< 1 deg", "range": "< 1 %"}
COVERED = ("centre_x", "centre_y", "centre_z", "range", "normal_angle_x", "normal_angle_y")


@dataclass(frozen=True)
class Pose:
    spec: FlangeSpec
    tilt_deg: float


@dataclass
class Outcome:
    """One pair measured by one method: errors against the truth, coverage counts, time."""

    pose: Pose
    normal_deg: float
    centre_mm: float
    range_pct: float
    within: int
    stated: int
    ms: float
    birge: float = float("nan")
    problem: str | None = None


def poses(quick: bool, seed: int = 3) -> list[Pose]:
    """The grid: each tilt about a direction drawn per pose (not only about X)."""
    sizes, distances, tilts = (
        ((250.0,), (1000.0, 2000.0), (0.0, 15.0, 45.0))
        if quick
        else ((200.0, 300.0), (1000.0, 1500.0, 2000.0, 3000.0), (0.0, 8.0, 15.0, 30.0, 45.0))
    )
    rng = np.random.default_rng(seed)
    out = []
    for d_ring in sizes:
        for distance in distances:
            for tilt in tilts:
                phi = rng.uniform(0, 2 * np.pi)
                # tilted by `tilt` from frontal about the direction phi: X then Y components
                tx = float(np.degrees(np.arcsin(np.sin(np.radians(tilt)) * np.sin(phi))))
                ty = float(np.degrees(np.arctan(np.tan(np.radians(tilt)) * np.cos(phi))))
                out.append(Pose(FlangeSpec(distance, tx, ty, d_ring), tilt))
    return out


def _run(
    cell: FlangeCell, frames: dict[str, np.ndarray], method: str, check: bool = False
) -> PipelineResult:
    params = TypeAdapter(PIPE.params_type).validate_python(
        {**COLOURS, "method": method, "cross_check": check}
    )
    images = [InputImage.of(role, f"{role}.png", px) for role, px in frames.items()]
    return PIPE.run(images, cell.calibration, params, lambda f, s: None)


def measure(
    cell: FlangeCell,
    pose: Pose,
    pair: tuple[dict[str, np.ndarray], dict],
    method: str,
    check: bool = False,
) -> Outcome:
    frames, truth = pair
    c_true = np.array(truth["centre_world_mm"])
    n_true = np.array(truth["normal_world"])
    true_values = dict(
        zip(("normal_tilt", "normal_angle_x", "normal_angle_y"), normal_angles(n_true), strict=True)
    )
    true_values |= {f"centre_{a}": float(c_true[k]) for k, a in enumerate("xyz")}
    true_values["range"] = float(np.linalg.norm(c_true))
    true_values["diameter"] = 2 * float(truth["ring_radii_mm"][1])
    try:
        result = _run(cell, frames, method, check)
    except Exception as exc:  # a refused pair is a result of the bench, not its end
        return Outcome(pose, np.nan, np.nan, np.nan, 0, 0, np.nan, problem=str(exc))
    # the measurement's stages (the ring's edges and 3D circle, or the paper's), without
    # the job's pictures
    ms = sum(v for k, v in result.stage_ms.items() if k.startswith("frame"))
    if check:  # the cross-check's stage is not the method's time
        ms = float("nan")
    got = {f.name: f for f in result.features}
    centre = np.array([got[f"centre_{a}"].value for a in "xyz"], dtype=float)
    n = normal_of_angles(*(float(got[f"normal_angle_{a}"].value or 0.0) for a in "xy"))
    within = stated = 0
    for name in (*COVERED, "diameter"):
        f = got.get(name)
        if f is None or f.value is None or f.uncertainty is None:
            continue
        stated += 1
        within += abs(f.value - true_values[name]) <= 2 * f.uncertainty
    return Outcome(
        pose,
        float(np.degrees(np.arccos(np.clip(n @ n_true, -1, 1)))),
        float(np.linalg.norm(centre - c_true)),
        float(100 * abs(np.linalg.norm(centre) - true_values["range"]) / true_values["range"]),
        within,
        stated,
        ms,
        float(got["range"].details.get("fit_birge_ratio", np.nan)),
    )


def _p95(values: Sequence[float]) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, 95)) if len(v) else float("nan")


def _band(outcomes: Sequence[Outcome], lo: float, hi: float, d_lo: float, d_hi: float) -> float:
    return _p95(
        [
            o.normal_deg
            for o in outcomes
            if lo <= o.pose.tilt_deg <= hi and d_lo <= o.pose.spec.distance_mm <= d_hi
        ]
    )


def _coverage(outcomes: Sequence[Outcome]) -> str:
    ok = [o for o in outcomes if o.problem is None]
    within, stated = sum(o.within for o in ok), sum(o.stated for o in ok)
    return f"{within / stated:.0%}" if stated else "-"


def _rows(outcomes: Sequence[Outcome], checked: Sequence[Outcome] = ()) -> dict[str, str]:
    ok = [o for o in outcomes if o.problem is None]
    return {
        "normal p95, tilt >= 15, <= 1.5 m, deg": f"{_band(ok, 15, 90, 0, 1500):.3f}",
        "normal p95, tilt 8-45, 1-2 m, deg": f"{_band(ok, 8, 45, 1000, 2000):.3f}",
        "normal p95, tilt < 8 at 2 m, deg": f"{_band(ok, 0, 7.9, 2000, 2000):.3f}",
        "normal p95, all, deg": f"{_p95([o.normal_deg for o in ok]):.3f}",
        "centre error p95, mm": f"{_p95([o.centre_mm for o in ok]):.3f}",
        "centre error max, mm": f"{max((o.centre_mm for o in ok), default=np.nan):.3f}",
        "range error p95, %": f"{_p95([o.range_pct for o in ok]):.4f}",
        "truth within 2u": _coverage(outcomes),
        "  cross-checked by the other method": _coverage(checked) if checked else "-",
        "Birge ratio of the edges about the circle": f"{np.median([o.birge for o in ok]):.2f}"
        if ok and np.isfinite([o.birge for o in ok]).any()
        else "-",
        "time per pair, median ms": f"{np.median([o.ms for o in ok]):.0f}" if ok else "-",
        "pairs refused": f"{len(outcomes) - len(ok)}/{len(outcomes)}",
    }


GOAL_TEXT = {
    "normal p95, tilt >= 15, <= 1.5 m, deg": f"<= {GOALS['steep']}",
    "normal p95, tilt 8-45, 1-2 m, deg": f"<= {GOALS['band']}",
    "normal p95, tilt < 8 at 2 m, deg": f"<= {GOALS['frontal']}",
    "normal p95, all, deg": PAPER["normal"],
    "centre error p95, mm": f"<= {GOALS['centre']}",
    "centre error max, mm": f"<= {GOALS['centre']}",
    "range error p95, %": f"<= {GOALS['range']} ({PAPER['range']})",
    "truth within 2u": "90-98 %",
    "  cross-checked by the other method": "90-98 %",
    "Birge ratio of the edges about the circle": "~1",
    "time per pair, median ms": f"<= {GOALS['ms']:.0f}",
    "pairs refused": "0",
}


def table(columns: dict[str, dict[str, str]]) -> None:
    names = list(columns)
    print(f"{'':40}" + "".join(f"{n:>20}" for n in names) + f"{'goal (paper)':>22}")
    for row in GOAL_TEXT:
        print(
            f"{row:40}" + "".join(f"{columns[n][row]:>20}" for n in names) + f"{GOAL_TEXT[row]:>22}"
        )


def _calibration_line(cell: FlangeCell) -> str:
    got, true = (c.poses["right"].t_cam_ref for c in (cell.calibration, cell.truth))
    f_got, f_true = (c.cameras["left"].camera_matrix[0, 0] for c in (cell.calibration, cell.truth))
    return (
        f"baseline {np.linalg.norm(got):.3f} mm (truth {np.linalg.norm(true):.3f}), "
        f"left fx {f_got:.2f} px (truth {f_true:.2f})"
    )


def _conditions(cell: FlangeCell) -> None:
    print("\nOwn renderer, 250 mm ring at 1.5 m tilted 20 deg, harder scenes (CellGauge method):")
    print(f"{'scene':44}{'normal deg':>12}{'centre mm':>12}{'range %':>10}  problem")
    scenes = {
        "plain": FlangeSpec(1500, 20, 0),
        "the arm across the ring (20 % hidden)": FlangeSpec(1500, 20, 0, occluder=True),
        "a ring-coloured plate beside it": FlangeSpec(1500, 20, 0, distractor=True),
        "right camera at 0.6 of the light": FlangeSpec(1500, 20, 0, light_gains=(1.0, 0.6)),
        "all three": FlangeSpec(
            1500, 20, 0, occluder=True, distractor=True, light_gains=(1.0, 0.6)
        ),
    }
    for name, spec in scenes.items():
        o = measure(cell, Pose(spec, 20.0), cell.pair(spec, 7), "circle_3d")
        print(
            f"{name:44}{o.normal_deg:>12.4f}{o.centre_mm:>12.4f}{o.range_pct:>10.4f}  "
            + (o.problem or "")
        )


def _speed(cell: FlangeCell) -> None:
    frames, _ = cell.pair(FlangeSpec(1500, 20, 10), 9)
    print("\nTime per pair, 1280 x 960, median of 5 (ms per stage; overlay and scene: the job's")
    print("pictures, after the measurement)")
    for method in ("circle_3d", "paper"):
        runs = [_run(cell, frames, method) for _ in range(5)]
        stages = {k: float(np.median([r.stage_ms[k] for r in runs])) for k in runs[0].stage_ms}
        total = sum(stages.values())
        print(
            f"  {method:10} {total:7.1f}  "
            + "  ".join(f"{k} {v:.1f}" for k, v in stages.items() if v >= 0.05)
        )


def main(quick: bool) -> None:
    views = 10 if quick else 16
    grid = poses(quick)
    print(
        f"Paper 002 flange pose: {len(grid)} poses per renderer, calibration from {views} "
        "board views"
    )
    cells = []
    t0 = time.perf_counter()
    cells.append(own_cell(views))
    print(f"(own renderer: boards and calibration {time.perf_counter() - t0:.0f} s)")
    try:
        t0 = time.perf_counter()
        cells.append(mitsuba_cell(views, 16 if quick else 36))
        print(f"(Mitsuba: boards or cache, and calibration {time.perf_counter() - t0:.0f} s)")
    except ImportError as exc:
        print(
            f"(Mitsuba not installed, second renderer skipped: {exc}; "
            "pip install -e '.[validation]')"
        )
    columns = {}
    for cell in cells:
        t0 = time.perf_counter()
        outcomes: dict[str, list[Outcome]] = {"circle_3d": [], "paper": []}
        checked: list[Outcome] = []  # the paper's method with the 3D circle as its check
        for k, pose in enumerate(grid):
            pair = cell.pair(pose.spec, k)
            for method, found in outcomes.items():
                found.append(measure(cell, pose, pair, method))
            checked.append(measure(cell, pose, pair, "paper", check=True))
        name = cell.name.split()[0]
        columns[f"CellGauge ({name})"] = _rows(outcomes["circle_3d"])
        columns[f"paper SGBM ({name})"] = _rows(outcomes["paper"], checked)
        print(
            f"({cell.name}: {len(grid)} pairs measured both ways, {time.perf_counter() - t0:.0f} s)"
        )
    print()
    table(columns)
    for cell in cells:
        print(f"  {cell.name}: calibration from its rendered boards: {_calibration_line(cell)}")
    _conditions(cells[0])
    _speed(cells[0])
