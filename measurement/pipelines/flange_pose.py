"""flange_pose: the 3-D centre and normal of a pipe flange's coloured docking interface from a
calibrated stereo pair, per pair and along an approach (paper 002).

Per frame (one image of each camera): the ring is segmented by its colour (the recipe's HSV
thresholds) and found as an annulus -> each contour's subpixel edge points on a colour-
contrast image and an ellipse per contour per view -> the ring fitted as two concentric 3D
circles to both views' edges (measurement.flange.circle3d), or by the paper's method (SGBM,
a RANSAC plane, the centroid's ray), the other method run as a cross-check. A sequence of
frames is smoothed (constant-velocity RTS); the pose features are the last frame's, smoothed.

A frame that is refused (no ring, ring clipped, no annulus, a contour scattering beyond the
recipe's limit, views that disagree, RANSAC keeping under half) says why in its
``frame_<k>.range`` feature; the others are measured. A single pair that is refused fails
the job with the reason.
"""

import csv
import io
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from measurement.camera import Calibration
from measurement.errors import InvalidInput, MeasurementError
from measurement.flange.circle3d import PosedCamera
from measurement.flange.overlay import view_overlay
from measurement.flange.pair import PairResult, measure_pair
from measurement.flange.pose import (
    FlangePose,
    disagreement,
    normal_angles,
    normal_of_angles,
    pose_values,
)
from measurement.flange.recipe import (
    CROSS_CHECK_FEATURES,
    POSE_FEATURES,
    FlangePoseParams,
    features_of,
)
from measurement.flange.scene import flange_scene
from measurement.flange.trajectory import smooth
from measurement.pipelines.base import (
    Column,
    DataFile,
    FeatureSpec,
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


def _measure_frame(
    group: dict[str, InputImage],
    params: FlangePoseParams,
    cameras: tuple[PosedCamera, PosedCamera],
    covariance: np.ndarray | None,
    clock: StageClock,
    stage: str,
) -> tuple[PairResult, dict[str, np.ndarray]]:
    decoded = group_pixels(group, {r: c[0] for r, c in zip(params.roles, cameras, strict=True)})
    # alpha carries no colour
    frames = {r: p[..., :3] if p.ndim == 3 else p for r, p in decoded.items()}
    return measure_pair(frames, params, cameras, covariance, clock, stage), frames


def _features(pose: FlangePose, details: dict[str, float | str]) -> list[MeasuredFeature]:
    values = pose_values(pose)
    share = pose.calibration_share()
    shares = pose_values(share) if share is not None else {}
    missing = (
        "the paper's method does not propagate the calibration's uncertainty itself: the 3D "
        "circle of the same pair gives its share where it is fitted (cross_check)"
        if pose.method == "paper"
        else "the calibration has no pose covariance"
    )
    out = []
    for name, (value, u) in values.items():
        d = dict(details)
        if name in shares:
            d["u_calibration"] = shares[name][1]
        else:
            d["u_calibration_missing"] = missing
        spec = POSE_FEATURES[name]
        out.append(MeasuredFeature(name, value, spec.unit, u, d, spec.natural_zero))
    return out


def _smoothed_last(
    measured: Sequence[tuple[int, float, PairResult]], params: FlangePoseParams
) -> tuple[FlangePose, np.ndarray, dict[int, dict[str, float]]]:
    """The last frame's pose smoothed along the sequence, the smoothed centres (K, 3), and
    per frame its smoothed range and tilt."""
    poses = [r.pose for _, _, r in measured]
    # the frames' own scatter is smoothed; the calibration's share, the same in every frame,
    # is added back as it is
    vals = [pose_values(p.without_calibration()) for p in poses]
    keys = ("centre_x", "centre_y", "centre_z", "normal_angle_x", "normal_angle_y")
    z = np.array([[v[k][0] for k in keys] for v in vals])
    s = np.array([[v[k][1] for k in keys] for v in vals])
    accel = np.array([params.accel_mm_s2] * 3 + [params.angular_accel_deg_s2] * 2)
    sm = smooth([t for _, t, _ in measured], z, s, accel)
    per_frame = {}
    for (k, _, _), x in zip(measured, sm.values, strict=True):
        per_frame[k] = {
            "smoothed_range": float(np.linalg.norm(x[:3])),
            "smoothed_tilt": normal_angles(normal_of_angles(x[3], x[4]))[0],
        }
    last = poses[-1].without_calibration()
    normal = normal_of_angles(sm.values[-1, 3], sm.values[-1, 4])
    ratio = sm.sigmas[-1] / s[-1]
    scale = np.r_[ratio[:3], [float(np.mean(ratio[3:]))] * 2]
    cal = poses[-1].calibration
    cov = last.covariance * np.outer(scale, scale) + (0.0 if cal is None else cal)
    smoothed = replace(poses[-1], centre=sm.values[-1, :3], normal=normal, covariance=cov)
    return smoothed, sm.values[:, :3], per_frame


def _job_features(
    pose: FlangePose, last: PairResult, frame: int, params: FlangePoseParams
) -> list[MeasuredFeature]:
    """The pose's features (of frame ``frame``; u_calibration: the calibration's share) and
    the methods' disagreement (not measured, with the reason, where the other failed)."""
    details: dict[str, float | str] = {"method": pose.method, "frame": float(frame)}
    if last.ring is not None and pose.method == "circle_3d":
        check = last.ring.check
        details["fit_birge_ratio"] = check.birge_ratio
        details["fit_rms_ratio"] = max(last.ring.rms_ratio)
        if (warning := check.warning()) is not None:
            details["u_inflation"] = check.factor
            details["warning"] = warning
    if last.warning is not None:
        details["u_inflation"] = last.inflation
        details["warning"] = last.warning
    features = _features(pose, details)
    if not params.cross_check:
        return features
    if last.other is None:
        reason = f"the other method failed: {last.other_error}"
        return features + [
            MeasuredFeature.missing(name, spec.unit, reason)
            for name, spec in CROSS_CHECK_FEATURES.items()
        ]
    for name, (value, u) in disagreement(last.pose, last.other).items():
        spec = CROSS_CHECK_FEATURES[name]
        other = {"other_method": last.other.method}
        features.append(MeasuredFeature(name, value, spec.unit, u, other, True))
    return features


def _frame_feature(
    k: int, result: PairResult | str, smoothed: dict[str, float] | None
) -> list[MeasuredFeature]:
    if isinstance(result, str):
        failed: dict[str, float | str] = {"status": "failed", "error": result}
        return [MeasuredFeature(f"frame_{k}.range", None, "mm", None, failed, not_measured=result)]
    v = pose_values(result.pose)
    details: dict[str, float | str] = {"status": "ok", "tilt": v["normal_tilt"][0]}
    details["tilt_u"] = v["normal_tilt"][1]
    if smoothed:
        details.update(smoothed)
    return [MeasuredFeature(f"frame_{k}.range", v["range"][0], "mm", v["range"][1], details)]


def _trajectory_csv(
    rows: Sequence[tuple[int, float, PairResult | str]], smoothed_centres: dict[int, np.ndarray]
) -> DataFile:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(
        [
            "frame",
            "time_s",
            "x_mm",
            "y_mm",
            "z_mm",
            "tilt_deg",
            "smoothed_x_mm",
            "smoothed_y_mm",
            "smoothed_z_mm",
            "problem",
        ]
    )
    for k, t, r in rows:
        if isinstance(r, str):
            w.writerow([k, t, "", "", "", "", "", "", "", r])
            continue
        v = pose_values(r.pose)
        sx = smoothed_centres[k]
        w.writerow(
            [k, t, *np.round(r.pose.centre, 4), round(v["normal_tilt"][0], 5), *np.round(sx, 4), ""]
        )
    return DataFile("trajectory.csv", "text/csv", out.getvalue().encode())


def _measure_frames(
    grouped: dict[int, dict[str, InputImage]],
    params: FlangePoseParams,
    cameras: tuple[PosedCamera, PosedCamera],
    covariance: np.ndarray | None,
    clock: StageClock,
) -> tuple[list[tuple[int, float, PairResult | str]], dict[str, np.ndarray]]:
    """Each frame's result or why it was refused (one frame alone: raised), and the last
    measured frame's images."""
    order = sorted(grouped)
    results: list[tuple[int, float, PairResult | str]] = []
    last_frames: dict[str, np.ndarray] = {}
    # frames without a time are taken 1 s apart
    times = group_times(grouped, order, "frame") or [float(k) for k in order]
    for k, t in zip(order, times, strict=True):
        try:
            result, frames = _measure_frame(
                grouped[k], params, cameras, covariance, clock, f"frame{k}"
            )
        except InvalidInput:
            raise  # the job's inputs are wrong, not the frame's view of the ring
        except MeasurementError as exc:
            if len(order) == 1:
                raise
            results.append((k, t, f"frame {k} refused: {exc}"))
        else:
            results.append((k, t, result))
            last_frames = frames
    return results, last_frames


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: FlangePoseParams,
    progress: Progress,
    input_files: Sequence[InputFile] = (),  # none taken; `files` are its result files
) -> PipelineResult:
    if calibration is None:
        raise InvalidInput("flange_pose needs a stereo calibration")
    cameras = posed_cameras(calibration, params.roles)
    covariance = calibration.poses[params.roles[1]].covariance
    grouped = by_group(images, params.roles, "frame")
    stages = [f"frame{k}.{s}" for k in sorted(grouped) for s in ("edges", "circle", "paper")]
    clock = StageClock(progress, [*stages, "trajectory", "overlay", "scene"])
    results, last_frames = _measure_frames(
        grouped, params, (cameras[0], cameras[1]), covariance, clock
    )
    measured = [(k, t, r) for k, t, r in results if isinstance(r, PairResult)]
    if not measured:
        raise MeasurementError(
            "no frame of the sequence was measured: " + "; ".join(str(r) for _, _, r in results)
        )
    sequence = len(results) > 1
    with clock.stage("trajectory"):
        if sequence and len(measured) > 1:
            pose, centres, per_frame = _smoothed_last(measured, params)
        else:
            pose, centres, per_frame = measured[-1][2].pose, None, {}
    frame, _, last = measured[-1]
    features = _job_features(pose, last, frame, params)
    files: tuple[DataFile, ...] = ()
    if sequence:
        for k, _, r in results:
            features.extend(_frame_feature(k, r, per_frame.get(k)))
        kept = centres if centres is not None else [r.pose.centre for _, _, r in measured]
        smoothed_centres = {k: c for (k, _, _), c in zip(measured, kept, strict=True)}
        files = (_trajectory_csv(results, smoothed_centres),)
    vectors = (
        MeasuredVector(
            "centre", ("x", "y", "z"), ("mm",) * 3, pose.centre, pose.covariance[:3, :3], "rig"
        ),
    )
    with clock.stage("overlay"):
        # the last frame as measured (before smoothing): what its pictures show
        shown = _features(last.pose, {})
        overlays = (
            tuple(  # none where the paper's method ran alone: no edges to show
                view_overlay(f"{role}_ring.png", last_frames[role], view, last.pose, shown)
                for role, view in zip(params.roles, last.views, strict=True)
            )
            if last.views
            else ()
        )
    with clock.stage("scene"):
        scene = flange_scene(
            [(k, r.pose, r.views) for k, _, r in measured],
            centres,
            list(zip(params.roles, cameras, strict=True)),
        )
    progress(1.0, "done")
    return PipelineResult(
        features=tuple(features),
        overlays=overlays,
        stage_ms=clock.ms,
        scene=scene,
        vectors=vectors,
        files=files,
    )


PIPELINE = register(
    Pipeline(
        name="flange_pose",
        version="1.0",
        summary="3-D centre and normal of a pipe flange's coloured docking interface from a "
        "calibrated stereo pair, per pair and along an approach sequence (paper 002).",
        params_type=FlangePoseParams,
        run=run,
        features={
            **POSE_FEATURES,
            **CROSS_CHECK_FEATURES,
            "frame_<k>.range": FeatureSpec(
                "mm", "range at frame k of a sequence (details: its tilt, the smoothed values)"
            ),
        },
        features_of=features_of,
        needs=Needs(
            cameras=2,
            calibration=frozenset({"intrinsics", "camera_poses"}),
            grouping="sequence",
            images=(2, 400),
        ),
        sections=(
            ResultSection(
                "frames",
                "Approach (per frame)",
                "table",
                r"^frame_(\d+)\.range$",
                "Frame",
                (
                    Column("Range mm", ("measured",), "number", 2),
                    Column("Smoothed range mm", ("smoothed_range",), "number", 2),
                    Column("Tilt deg", ("tilt",), "number", 3),
                    Column("Smoothed tilt deg", ("smoothed_tilt",), "number", 3),
                    Column("Status", ("status",), "status"),
                    Column("Problem", ("error",), "problem"),
                ),
            ),
            ResultSection(
                "approach",
                "Approach: range and tilt against frame",
                "series",
                r"^frame_(\d+)\.range$",
                "Frame",
                (
                    Column("Range mm", ("measured", "smoothed_range")),
                    Column("Tilt deg", ("tilt", "smoothed_tilt")),
                ),
            ),
            ResultSection("centre", "Ring centre (rig frame)", "vectors", r"^centre$"),
        ),
    )
)
