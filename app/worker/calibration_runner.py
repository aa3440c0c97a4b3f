"""Calibration jobs: run a calibration session on its stored views and store the result and
the quality report on the session."""

from typing import Any, cast, get_args

import numpy as np
from sqlalchemy import update
from sqlalchemy.orm import Session

from app.context import Context
from app.db.models import CalibrationSession, CalibrationStatus
from app.images import load_pixels
from app.services.calibration_codec import from_measurement
from app.services.calibrations import fit_options, get_calibration, session_targets, view_key
from app.services.job_lifecycle import Claim
from app.services.jobs import get_job
from app.services.rigs import get_rig
from app.worker.outcome import Outcome
from measurement.calibration.bundle import BundleAdjustment
from measurement.calibration.mono import DistortionModel, MonoCalibration
from measurement.calibration.session import Mode, SessionResult, Shot, run_session
from measurement.calibration.stereo import rectify
from measurement.errors import InvalidInput
from measurement.progress import Progress, StageTimes


def calibrate(ctx: Context, claim: Claim, progress: Progress) -> Outcome:
    with ctx.db.session() as s:
        job = get_job(s, claim.job_id)
        cal = get_calibration(s, job.calibration_id or 0)
        cal_id, mode, model = cal.id, cal.mode, cal.camera_model
        targets = session_targets(cal)  # checked when the session was created
        cameras = get_rig(s, cal.rig_id).cameras
        sizes = {c.role: (c.width, c.height) for c in cameras}
        options, models = fit_options(cal.options, model, list(sizes), mode)
        views = [(v.camera_role, v.filename, v.blob_sha256, v.target_index) for v in cal.views]
    # checked when the session was created; a row edited since is refused here
    if model not in get_args(DistortionModel) or mode not in get_args(Mode):
        raise InvalidInput(f"calibration {cal_id}: unknown model {model!r} or mode {mode!r}")
    _set_status(ctx, cal_id, "running")
    timed = StageTimes(progress)
    timed(0.0, "loading views")
    shots: dict[str, list[Shot]] = {}
    for role in sizes:  # the rig's camera order: the first camera is the reference
        mine = [(name, sha, shows) for r, name, sha, shows in views if r == role]
        if mine:
            shots[role] = [
                Shot(view_key(name, role, k), name, load_pixels(ctx.blobs.path(sha)), shows)
                for k, (name, sha, shows) in enumerate(mine)
            ]
    result = run_session(
        shots,
        targets,
        cast(DistortionModel, model),
        cast(Mode, mode),
        sizes,
        timed,
        options,
        models,
    )
    stored, quality = result_json(result), quality_json(result)

    def write(s: Session) -> None:
        s.execute(
            update(CalibrationSession)
            .where(CalibrationSession.id == cal_id)
            .values(status="succeeded", result=stored, quality=quality, verdict=result.verdict)
        )

    return Outcome({"stage_ms": timed.ms}, write)


def _set_status(ctx: Context, cal_id: int, status: CalibrationStatus) -> None:
    with ctx.db.transaction() as s:
        s.execute(
            update(CalibrationSession).where(CalibrationSession.id == cal_id).values(status=status)
        )


def result_json(r: SessionResult) -> dict[str, Any]:
    """The stored result: cameras, reference planes and each further camera's pose in the
    first camera's frame (what measurement jobs use), plus stereo rectification."""
    calibration = r.rig_calibration()
    intrinsics = dict(calibration.cameras)
    out = from_measurement(calibration)
    out["stereo"] = {}
    for a, b in r.stereo:
        pose = r.pair_pose(a, b)
        R1, R2, P1, P2, Q = rectify(intrinsics[a], intrinsics[b], pose.R, pose.t)
        out["stereo"][f"{a}-{b}"] = {
            "R": pose.R.tolist(),
            "t": pose.t.tolist(),
            "baseline_mm": float(np.linalg.norm(pose.t)),
            "R1": R1.tolist(),
            "R2": R2.tolist(),
            "P1": P1.tolist(),
            "P2": P2.tolist(),
            "Q": Q.tolist(),
        }
    return out


def _sigma_check(cal: MonoCalibration) -> dict[str, Any] | None:
    """The leave-one-view-out check of the stated sigmas (the std above are the larger)."""
    j = cal.jackknife
    if j is None:
        return None
    return {
        "views": j.views,
        "ratio": j.ratio,
        "formal_std": j.formal_std,
        "jackknife_std": j.std,
    }


def quality_json(r: SessionResult) -> dict[str, Any]:
    cameras = {}
    for role, c in r.cameras.items():
        q, cal = c.quality, c.calibration
        cameras[role] = {
            "verdict": q.verdict,
            "rule": q.rule,
            "advice": list(q.advice),
            "rms_px": q.rms,
            "view_rms_px": q.view_rms,
            "tilt_deg": q.tilt_deg,
            "coverage": q.coverage,
            "coverage_grid": q.coverage_grid.tolist(),
            "std": q.std,
            "sigma_check": _sigma_check(cal),
            "projection_sigma": None
            if q.projection_sigma is None
            else {
                "x": q.projection_sigma[0].tolist(),
                "y": q.projection_sigma[1].tolist(),
                "sigma_px": q.projection_sigma[2].tolist(),
            },
            "rejected": [{"view": v, "reason": why, "detail": d} for v, why, d in q.rejected],
            # by view, the target points left out as outlier corners
            "corner_outliers": {v: list(ids) for v, ids in cal.corner_outliers.items()},
            "residuals_px": {
                v: res.tolist() for v, res in zip(cal.views, cal.residuals, strict=True)
            },
            # where each residual was measured: the view's image points as solved (px)
            "points_px": {v: pts.tolist() for v, pts in zip(cal.views, cal.points, strict=True)},
        }
    stereo = {
        f"{a}-{b}": {
            "rms_px": s.rms,
            "baseline_mm": s.baseline_mm,
            "baseline_std_mm": s.baseline_std_mm,
            "row_error_rms_px": s.row_error_rms,
            "pair_rms_px": s.pair_rms,
            "rejected": [
                {"view": v.name, "reason": v.reason, "detail": v.detail} for v in s.rejected
            ],
            "reordered": list(s.reordered),
            "unpaired": list(r.unpaired.get((a, b), ())),
        }
        for (a, b), s in r.stereo.items()
    }
    out: dict[str, Any] = {
        "verdict": r.verdict,
        "rule": r.rule,
        "advice": list(r.advice),
        "cameras": cameras,
        "stereo": stereo,
        "reference_plane_rms_px": r.reference_rms,
    }
    if r.loop is not None:
        out["loop_closure"] = {"rotation_deg": r.loop[0], "translation_mm": r.loop[1]}
    if r.bundle is not None:
        out["bundle"] = _bundle_json(r.bundle, r.against_pairwise())
    return out


def _bundle_json(
    b: BundleAdjustment, against_pairwise: dict[str, tuple[float, float]]
) -> dict[str, Any]:
    return {
        "rms_px": b.rms,
        "camera_rms_px": b.camera_rms,
        "shots": b.shots,
        "std": {role: b.std(role) for role in b.intrinsics},
        "against_pairwise": {
            role: {"rotation_deg": deg, "translation_mm": mm}
            for role, (deg, mm) in against_pairwise.items()
        },
        "rejected": [{"view": v.name, "reason": v.reason, "detail": v.detail} for v in b.rejected],
        "reordered": list(b.reordered),
    }
