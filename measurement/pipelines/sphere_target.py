"""sphere_target: the 6-DoF pose of a coded sphere artefact and the robot TCP it is mounted
on, from three or more calibrated cameras; with the robot's TCP log, the path's errors and
ISO 9283 pose accuracy and repeatability (paper 003).

Per image set (one image of each camera): every view's sphere outlines (subpixel edges,
arc coverage) -> each outline's grazing cone -> the spheres matched across views and
triangulated from the cones' axes -> identified against the artefact by their distances ->
the artefact's pose by a weighted Kabsch fit, the TCP through the recipe's tool offset
(measurement.spheres). Several image sets are the stops of a path; a path recipe takes the
robot's log of the same stops and reports each stop's error and the ISO 9283 figures
(measurement.spheres.path).

The rig's calibration is checked first: one whose pairwise loop closure exceeds the recipe's
limits is refused; one calibrated pair by pair (no bundle adjustment) is used with a warning,
for its pairs' cross-covariances are unknown.
"""

import csv
import io
from collections.abc import Sequence

import numpy as np

from measurement.camera import Calibration
from measurement.errors import InvalidInput, MeasurementError
from measurement.pipelines.base import (
    Column,
    DataFile,
    FeatureSpec,
    FileSlot,
    InputFile,
    InputImage,
    MeasuredFeature,
    MeasuredVector,
    Needs,
    Pipeline,
    PipelineResult,
    ResultSection,
    register,
)
from measurement.pipelines.inputs import by_group, group_pixels, group_times, posed_cameras
from measurement.progress import Progress, StageClock
from measurement.spheres.calibration_share import rig_covariance
from measurement.spheres.measure import STAGES, SetResult, measure_set
from measurement.spheres.overlay import view_overlay
from measurement.spheres.path import PathResult, PoseStatistics, Stop, path_errors
from measurement.spheres.recipe import (
    PATH_FEATURES,
    POSE_FEATURES,
    SphereTargetParams,
    features_of,
)
from measurement.spheres.robot_log import RobotLog, check_robot_log, parse_robot_log
from measurement.spheres.scene import sphere_scene

ROBOT_LOG = "robot_log"
TCP_KEYS = ("tcp_x", "tcp_y", "tcp_z", "tcp_rx", "tcp_ry", "tcp_rz")


def _rig_warning(calibration: Calibration, params: SphereTargetParams) -> str | None:
    """Refuses a rig whose loop does not close; the warning for one solved pairwise."""
    rig = calibration.rig
    if rig is None:
        return (
            "the calibration does not say how the rig was solved (no loop closure to check "
            "it by): calibrate the rig with a multi-camera session"
        )
    deg, mm = rig.loop_deg, rig.loop_mm
    if (
        deg is not None
        and mm is not None
        and (deg > params.max_loop_deg or mm > params.max_loop_mm)
    ):
        raise MeasurementError(
            f"the rig's calibration does not close: its pairwise loop closure is {deg:.3f} deg "
            f"and {mm:.2f} mm, over the recipe's {params.max_loop_deg} deg and "
            f"{params.max_loop_mm} mm (a camera moved, or the pairs saw different boards): "
            "recalibrate the rig"
        )
    if rig.method == "pairwise":
        return (
            "the rig was calibrated pair by pair, not bundle adjusted: the pairs' "
            "cross-covariances are unknown, so the calibration's share of u leaves them out"
        )
    return None


def _pose_features(
    result: SetResult, params: SphereTargetParams, warnings: Sequence[str]
) -> list[MeasuredFeature]:
    pose = result.pose
    u = np.sqrt(np.diag(pose.tcp_covariance))
    u_cal = None if pose.tcp_calibration is None else np.sqrt(np.diag(pose.tcp_calibration))
    details: dict[str, float | str] = {
        "spheres": float(len(result.used)),
        "limb_shift_mm": result.limb_shift_mm,
    }
    if warnings:
        details["warning"] = "; ".join(warnings)
    if result.pose.consistency.factor > 1 or result.rays_check.factor > 1:
        details["u_inflation"] = result.pose.consistency.factor * result.rays_check.factor
    out = []
    for k, name in enumerate(TCP_KEYS):
        d = dict(details)
        if u_cal is not None:
            d["u_calibration"] = float(u_cal[k])
        else:
            d["u_calibration_missing"] = "the calibration has no covariance"
        spec = POSE_FEATURES[name]
        out.append(MeasuredFeature(name, float(pose.tcp[k]), spec.unit, float(u[k]), d))
    L = pose.length_errors
    k_max = int(np.argmax(np.abs(L)))
    ids = params.artefact.ids
    idx = [k for k, _ in result.identified()]
    a, b = pose.pairs[k_max]
    rms_u = float(np.sqrt(np.mean(np.diag(pose.length_covariance))))
    out += [
        MeasuredFeature("spheres_used", float(len(result.used)), "", None, details),
        MeasuredFeature(
            "fit_rms",
            float(np.sqrt(np.mean(np.sum(pose.residuals**2, axis=1)))),
            "mm",
            None,
            {"birge_ratio": pose.consistency.birge_ratio},
            natural_zero=True,
        ),
        MeasuredFeature(
            "length_error_rms",
            float(np.sqrt(np.mean(L**2))),
            "mm",
            rms_u,
            {"lengths": float(len(L))},
            natural_zero=True,
        ),
        MeasuredFeature(
            "length_error_max",
            float(abs(L[k_max])),
            "mm",
            float(np.sqrt(pose.length_covariance[k_max, k_max])),
            {"between": f"{ids[idx[a]]}-{ids[idx[b]]}"},
            natural_zero=True,
        ),
    ]
    return out


def _sphere_features(result: SetResult, params: SphereTargetParams) -> list[MeasuredFeature]:
    """One per artefact sphere: its residual from the fitted artefact, or why not measured."""
    art = params.artefact
    by_index = {r.index: (i, r) for i, r in enumerate(result.spheres) if r.index is not None}
    used = {result.spheres[i].index: n for n, i in enumerate(result.used)}
    out = []
    for k, sid in enumerate(art.ids):
        name = f"sphere_{sid}.residual"
        if k not in by_index:
            reason = "not seen by two cameras (hidden, outside the images, or its outline cut)"
            out.append(
                MeasuredFeature(
                    name, None, "mm", None, {"status": "failed", "error": reason}, True, reason
                )
            )
            continue
        _, rep = by_index[k]
        d: dict[str, float | str] = {
            "diameter": rep.sphere.diameter,
            "diameter_u": rep.sphere.diameter_u,
            "diameter_nominal": float(art.diameters[k]),
            "views": ", ".join(f"{r} ({100 * c:.0f} %)" for r, c in rep.coverage.items()),
        }
        if rep.problem:
            d |= {"status": "failed", "error": rep.problem}
            out.append(MeasuredFeature(name, None, "mm", None, d, True, rep.problem))
            continue
        n = used[k]
        res = result.pose.residuals[n]
        d["status"] = "ok"
        u = float(np.sqrt(np.trace(rep.sphere.covariance) / 3))
        out.append(MeasuredFeature(name, float(np.linalg.norm(res)), "mm", u, d, True))
    return out


def _stop(k: int, t: float, result: SetResult, log: RobotLog) -> Stop:
    pose = result.pose
    R_log, p_log = log.at(t)
    return Stop(
        k,
        t,
        pose.R_rig_tcp,
        pose.tcp[:3],
        pose.tcp_covariance[:3, :3],
        pose.rotation_covariance,
        R_log,
        p_log,
    )


def _path_features(
    path: PathResult, stops: Sequence[Stop], rows: Sequence[tuple[int, float, SetResult | str]]
) -> list[MeasuredFeature]:
    errors = {s.number: e for s, e in zip(stops, path.errors, strict=True)}
    out = []
    for k, _, r in rows:
        name = f"stop_{k}.position_error"
        if isinstance(r, str):
            out.append(
                MeasuredFeature(name, None, "mm", None, {"status": "failed", "error": r}, True, r)
            )
            continue
        e = errors[k]
        d: dict[str, float | str] = {"status": "ok"}
        d |= {f"d{a}": float(v) for a, v in zip("xyz", e.position, strict=True)}
        d |= {"orientation_error": e.angle_deg, "orientation_error_u": e.angle_u_deg}
        u = float(np.sqrt(np.trace(e.position_covariance) / 3))
        d["u"] = u
        out.append(MeasuredFeature(name, float(np.linalg.norm(e.position)), "mm", u, d, True))
    for j, p in enumerate(path.poses, start=1):
        d = {"visits": _visits(p)}
        d |= {f"AP_{a}": float(v) for a, v in zip("abc", p.ap_abc, strict=True)}
        if p.rp_l is not None and p.rp_abc is not None:
            d["RP_l"] = p.rp_l
            d |= {f"RP_{a}": float(v) for a, v in zip("abc", p.rp_abc, strict=True)}
        out.append(MeasuredFeature(f"pose_{j}.AP_p", p.ap_p, "mm", p.ap_p_u, d, True))
    norms = [float(np.linalg.norm(e.position)) for e in path.errors]
    worst_ap = max(path.poses, key=lambda p: p.ap_p)
    repeated = [p for p in path.poses if p.rp_l is not None and p.rp_abc is not None]
    summary: list[tuple[str, float, float | None, dict[str, float | str]]] = [
        ("path.alignment_rms", path.alignment_rms_mm, None, {"stops": float(len(stops))}),
        ("path.position_error_max", max(norms), None, {}),
        ("path.orientation_error_max", max(e.angle_deg for e in path.errors), None, {}),
        ("iso9283.AP_p", worst_ap.ap_p, worst_ap.ap_p_u, {"visits": _visits(worst_ap)}),
        (
            "iso9283.AP_orientation",
            max(float(np.abs(p.ap_abc).max()) for p in path.poses),
            None,
            {},
        ),
    ]
    if repeated:
        worst_rp = max(repeated, key=lambda p: p.rp_l or 0.0)
        rp_abc = max(float(np.max(p.rp_abc)) for p in repeated if p.rp_abc is not None)
        summary += [
            ("iso9283.RP_l", worst_rp.rp_l or 0.0, None, {"visits": _visits(worst_rp)}),
            ("iso9283.RP_orientation", rp_abc, None, {}),
        ]
    for name, value, stated, about in summary:
        out.append(MeasuredFeature(name, value, PATH_FEATURES[name].unit, stated, about, True))
    if not repeated:
        why = "no commanded pose was visited twice: repeatability needs repeated visits"
        out += [
            MeasuredFeature.missing(name, PATH_FEATURES[name].unit, why)
            for name in ("iso9283.RP_l", "iso9283.RP_orientation")
        ]
    return out


def _visits(p: PoseStatistics) -> str:
    return ", ".join(str(v) for v in p.visits)


def _stops_csv(path: PathResult, stops: Sequence[Stop]) -> DataFile:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(
        [
            "stop",
            "time_s",
            "x_log_mm",
            "y_log_mm",
            "z_log_mm",
            "dx_mm",
            "dy_mm",
            "dz_mm",
            "position_error_mm",
            "da_deg",
            "db_deg",
            "dc_deg",
            "orientation_error_deg",
        ]
    )
    for s, e in zip(stops, path.errors, strict=True):
        w.writerow(
            [
                s.number,
                s.time_s,
                *np.round(s.p_base_tcp, 4),
                *np.round(e.position, 4),
                round(float(np.linalg.norm(e.position)), 4),
                *np.round(e.rotation_deg, 5),
                round(e.angle_deg, 5),
            ]
        )
    return DataFile("stop_errors.csv", "text/csv", out.getvalue().encode())


def _times(
    grouped: dict[int, dict[str, InputImage]], order: list[int], log: RobotLog | None
) -> list[float]:
    """Each stop's time: its images' timestamps; without them, the log's stops in their
    order (its stretches of rows standing still: as many as the job's stops), or without a
    log the stop numbers."""
    times = group_times(grouped, order, "stop")
    if times is not None:
        return times
    if log is None:
        return [float(k) for k in order]
    still = log.stops()
    if len(still) != len(order):
        raise InvalidInput(
            f"the images have no timestamps and the robot log stands still {len(still)} "
            f"times for the job's {len(order)} stops: give each image the time it was "
            "taken (timestamps), or a log with one row or one still stretch per stop"
        )
    return still


def _robot_log(files: Sequence[InputFile], params: SphereTargetParams) -> RobotLog | None:
    log = next((f for f in files if f.kind == ROBOT_LOG), None)
    if params.path and log is None:
        raise InvalidInput("a path recipe needs the robot's TCP log (a robot_log file)")
    if log is not None and not params.path:
        raise InvalidInput("this recipe measures single poses: a robot log needs a path recipe")
    return None if log is None else parse_robot_log(log.content())


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: SphereTargetParams,
    progress: Progress,
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    if calibration is None:
        raise InvalidInput("sphere_target needs a calibrated rig of three or more cameras")
    rig_warning = _rig_warning(calibration, params)
    cameras = dict(zip(params.roles, posed_cameras(calibration, params.roles), strict=True))
    cal = rig_covariance(calibration, params.roles)
    log = _robot_log(files, params)
    grouped = by_group(images, params.roles, "stop")
    order = sorted(grouped)
    times = _times(grouped, order, log)
    if log is not None:
        outside = [t for t in times if not log.covers(t)]
        if outside:
            raise InvalidInput(
                f"the robot log runs from {log.times[0]:g} s to {log.times[-1]:g} s: it does "
                f"not cover {len(outside)} stop(s), the first at {outside[0]:g} s"
            )
    stages = [f"stop{k}.{s}" for k in order for s in STAGES]
    clock = StageClock(progress, [*stages, "path", "overlay", "scene"])
    rows: list[tuple[int, float, SetResult | str]] = []
    last_frames: dict[str, np.ndarray] = {}
    intrinsics = {r: c[0] for r, c in cameras.items()}
    for k, t in zip(order, times, strict=True):
        try:
            frames = group_pixels(grouped[k], intrinsics)
            rows.append((k, t, measure_set(frames, cameras, params, cal, clock, f"stop{k}")))
            last_frames = frames
        except InvalidInput:
            raise
        except MeasurementError as exc:
            if len(order) == 1:
                raise
            rows.append((k, t, f"stop {k} refused: {exc}"))
    measured = [(k, t, r) for k, t, r in rows if not isinstance(r, str)]
    if not measured:
        raise MeasurementError("no stop was measured: " + "; ".join(str(r) for _, _, r in rows))
    last = measured[-1][2]
    warnings = [w for w in (rig_warning, *last.warnings) if w]
    features = _pose_features(last, params, warnings) + _sphere_features(last, params)
    files_out: tuple[DataFile, ...] = ()
    path = None
    if log is not None:
        with clock.stage("path"):
            stops = [_stop(k, t, r, log) for k, t, r in measured]
            path = path_errors(stops)
            features += _path_features(path, stops, rows)
            files_out = (_stops_csv(path, stops),)
    elif len(rows) > 1:
        features += _stop_features(rows)
    vectors = (
        MeasuredVector(
            "tcp",
            ("x", "y", "z"),
            ("mm",) * 3,
            last.pose.tcp[:3],
            last.pose.tcp_covariance[:3, :3],
            "rig",
        ),
    )
    with clock.stage("overlay"):
        overlays = tuple(
            view_overlay(
                f"{r}_spheres.png", last_frames[r], last.views[r], last, params, r, cameras[r]
            )
            for r in params.roles
        )
    with clock.stage("scene"):
        scene = sphere_scene(
            last,
            params,
            cameras,
            [r.pose.tcp[:3] for _, _, r in measured] if len(measured) > 1 else None,
        )
    progress(1.0, "done")
    return PipelineResult(tuple(features), overlays, clock.ms, scene, vectors, files_out)


def _stop_features(rows: Sequence[tuple[int, float, SetResult | str]]) -> list[MeasuredFeature]:
    """Without a log: each stop's TCP position (x in the table; y, z and the angles in its
    details)."""
    out = []
    for k, _, r in rows:
        name = f"stop_{k}.tcp_x"
        if isinstance(r, str):
            out.append(
                MeasuredFeature(
                    name, None, "mm", None, {"status": "failed", "error": r}, not_measured=r
                )
            )
            continue
        tcp, u = r.pose.tcp, np.sqrt(np.diag(r.pose.tcp_covariance))
        d: dict[str, float | str] = {
            "status": "ok",
            **{k2: float(v) for k2, v in zip(TCP_KEYS[1:], tcp[1:], strict=True)},
        }
        out.append(MeasuredFeature(name, float(tcp[0]), "mm", float(u[0]), d))
    return out


PIPELINE = register(
    Pipeline(
        name="sphere_target",
        version="1.0",
        summary="6-DoF pose of a coded sphere artefact and its robot's TCP from three or more "
        "calibrated cameras; with the robot's TCP log, the path's errors and ISO 9283 pose "
        "accuracy and repeatability (paper 003).",
        params_type=SphereTargetParams,
        run=run,
        features={
            **POSE_FEATURES,
            "sphere_<id>.residual": FeatureSpec(
                "mm", "sphere id's distance from the fitted artefact", True
            ),
            **PATH_FEATURES,
            "stop_<k>.position_error": FeatureSpec(
                "mm", "path job: stop k's TCP position error against the robot's log", True
            ),
            "pose_<j>.AP_p": FeatureSpec(
                "mm", "path job: ISO 9283 pose accuracy of commanded pose j", True
            ),
            "stop_<k>.tcp_x": FeatureSpec("mm", "several image sets without a log: stop k's TCP"),
        },
        features_of=features_of,
        needs=Needs(
            cameras=3,
            calibration=frozenset({"intrinsics", "camera_poses"}),
            grouping="sequence",
            images=(3, 3000),
            files=(
                FileSlot(
                    ROBOT_LOG,
                    "the robot's TCP log for a path job: CSV with a header t, x, y, z, qw, qx, "
                    "qy, qz (seconds; mm in the robot's base frame; unit quaternion, scalar first)",
                    check_robot_log,
                ),
            ),
        ),
        sections=(
            ResultSection(
                "spheres",
                "Spheres (last image set)",
                "table",
                r"^sphere_(.+)\.residual$",
                "Sphere",
                (
                    Column("Residual mm", ("measured",), "number", 4),
                    Column("Diameter mm", ("diameter",), "number", 3),
                    Column("Nominal mm", ("diameter_nominal",), "number", 3),
                    Column("Views (outline seen)", ("views",)),
                    Column("Status", ("status",), "status"),
                    Column("Problem", ("error",), "problem"),
                ),
            ),
            ResultSection(
                "stops",
                "Path: error per stop (robot base frame)",
                "table",
                r"^stop_(\d+)\.position_error$",
                "Stop",
                (
                    Column("Position error mm", ("measured",), "number", 4),
                    Column("u mm", ("u",), "number", 4),
                    Column("dx mm", ("dx",), "number", 4),
                    Column("dy mm", ("dy",), "number", 4),
                    Column("dz mm", ("dz",), "number", 4),
                    Column("Orientation error deg", ("orientation_error",), "number", 4),
                    Column("Status", ("status",), "status"),
                    Column("Problem", ("error",), "problem"),
                ),
            ),
            ResultSection(
                "path",
                "Path: errors against stop",
                "series",
                r"^stop_(\d+)\.position_error$",
                "Stop",
                (
                    Column("Position error mm", ("measured",)),
                    Column("Orientation error deg", ("orientation_error",)),
                ),
            ),
            ResultSection(
                "iso9283",
                "ISO 9283 per commanded pose",
                "table",
                r"^pose_(\d+)\.AP_p$",
                "Pose",
                (
                    Column("AP_p mm", ("measured",), "number", 4),
                    Column("RP_l mm", ("RP_l",), "number", 4),
                    Column("AP_a deg", ("AP_a",), "number", 4),
                    Column("AP_b deg", ("AP_b",), "number", 4),
                    Column("AP_c deg", ("AP_c",), "number", 4),
                    Column("Visits (stops)", ("visits",)),
                ),
            ),
            ResultSection(
                "stops_tcp",
                "TCP per image set",
                "table",
                r"^stop_(\d+)\.tcp_x$",
                "Stop",
                (
                    Column("x mm", ("measured",), "number", 3),
                    Column("y mm", ("tcp_y",), "number", 3),
                    Column("z mm", ("tcp_z",), "number", 3),
                    Column("Status", ("status",), "status"),
                    Column("Problem", ("error",), "problem"),
                ),
            ),
            ResultSection("tcp", "TCP (rig frame)", "vectors", r"^tcp$"),
        ),
    )
)
