"""Drift checks of a stored calibration (measurement.calibration.drift) and what a rig's
calibration history says: how old the active calibration is, whether it drifts."""

from dataclasses import dataclass, replace
from datetime import datetime
from typing import Any, BinaryIO, Literal

import cv2
import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.blobs import BlobStore
from app.db.models import CalibrationCheck, CalibrationSession, Rig, utcnow
from app.errors import Conflict, Unprocessable
from app.images import load_pixels
from app.services.calibration_codec import to_measurement
from app.services.calibrations import camera_role, get_calibration, target_spec, view_key
from app.services.retirement import refuse_retired
from app.services.rigs import get_rig
from app.services.target_check import CHECK_MAX_PIXELS, detection_slot
from app.services.uploads import StoredImage, record_image, store_image_file
from app.settings import Settings
from measurement.calibration.detect import TargetRejected, detect_target
from measurement.calibration.drift import DriftCheck, check_drift
from measurement.calibration.mono import View
from measurement.errors import MeasurementError

RigState = Literal["ok", "watch", "drifting", "stale", "uncalibrated"]
MAX_CHECK_IMAGES = 16  # a check is a few views per camera, not a calibration


@dataclass(frozen=True)
class Upload:
    source: BinaryIO
    filename: str
    role: str | None


def _views(
    stored: list[tuple[StoredImage, str]], target: dict[str, Any], blobs: BlobStore
) -> tuple[dict[str, dict[str, View]], list[dict[str, str]]]:
    """The board as detected in each image, by role and shot key; the images it was not
    found in, with the reason."""
    spec = target_spec(target)
    obj = spec.object_points()
    views: dict[str, dict[str, View]] = {}
    refused = []
    uploaded: dict[str, int] = {}
    for img, role in stored:
        mine = views.setdefault(role, {})
        # the shot's key by the upload order of the role's images, found or not, so that a
        # failed detection does not shift the pairing of the later ones
        key = view_key(img.filename, role, uploaded.setdefault(role, 0))
        uploaded[role] += 1
        try:
            det = detect_target(load_pixels(blobs.path(img.sha256)), spec)
        except (TargetRejected, MeasurementError) as exc:
            refused.append({"image": img.filename, "detail": str(exc)})
            continue
        pts = obj if det.ids is None else obj[det.ids]
        mine[key] = View(img.filename, det.points, pts, det.ids)
    return views, refused


def run_check(
    session: Session,
    blobs: BlobStore,
    settings: Settings,
    calibration_id: int,
    uploads: list[Upload],
) -> CalibrationCheck:
    """Check calibration ``calibration_id`` against a few new views of its (first) target;
    the images are stored with the check. The caller commits."""
    cal = get_calibration(session, calibration_id)
    refuse_retired(cal)
    if cal.result is None:
        raise Conflict(
            f"calibration {cal.id} is {cal.status}: it has no result to check",
            "calibration_not_ready",
        )
    if not uploads or len(uploads) > MAX_CHECK_IMAGES:
        raise Unprocessable(
            f"a drift check takes 1 to {MAX_CHECK_IMAGES} images (3 or more per camera "
            f"for a refit), got {len(uploads)}",
            "check_image_count",
        )
    cameras = {c.role: c for c in get_rig(session, cal.rig_id).cameras}
    stored = []
    for u in uploads:
        role = camera_role(u.filename, u.role, list(cameras))
        img = store_image_file(blobs, settings, u.source, u.filename)
        cam = cameras[role]
        if (img.info.width, img.info.height) != (cam.width, cam.height):
            raise Unprocessable(
                f"'{img.filename}' is {img.info.width}x{img.info.height} pixels but "
                f"camera '{role}' is {cam.width}x{cam.height}",
                "image_size_mismatch",
            )
        if img.info.width * img.info.height > CHECK_MAX_PIXELS:
            raise Unprocessable(
                f"'{img.filename}' has more than {CHECK_MAX_PIXELS // 1_000_000} MP: "
                "check large cameras with a calibration session instead",
                "image_too_large",
            )
        record_image(session, img)
        stored.append((img, role))
    with detection_slot():
        views, refused = _views(stored, cal.target, blobs)
        if not any(views.values()):
            raise Unprocessable(
                "the target was found in none of the images: "
                + "; ".join(f"{r['image']}: {r['detail']}" for r in refused),
                "target_not_found",
            )
        rms = {role: c["rms_px"] for role, c in (cal.quality or {}).get("cameras", {}).items()}
        spec = target_spec(cal.target)
        board = spec.object_points() if spec.centrosymmetric else None
        try:
            drift = check_drift(
                views, to_measurement(cal.result), rms, settings.drift_alarm_px, board
            )
        except (MeasurementError, cv2.error, np.linalg.LinAlgError, ValueError) as exc:
            raise Unprocessable(
                f"the views could not be checked against calibration {cal.id}: {exc}",
                "check_failed",
            ) from exc
    check = CalibrationCheck(
        calibration_id=cal.id,
        verdict=drift.verdict,
        drift_px=drift.drift_px,
        alarm_px=drift.alarm_px,
        rule=drift.rule,
        result=_result_json(drift, refused),
        images=[{"role": r, "filename": i.filename, "sha256": i.sha256} for i, r in stored],
    )
    session.add(check)
    session.flush()
    return check


def _result_json(d: DriftCheck, refused: list[dict[str, str]]) -> dict[str, Any]:
    return {
        "cameras": {
            role: {
                "views": c.views,
                "rms_px": c.rms_px,
                "calibration_rms_px": c.calibration_rms_px,
                "shift_px": c.shift_px,
                "shift_sigma_px": c.shift_sigma_px,
                "shift_max_px": c.shift_max_px,
                "refit": c.refit,
            }
            for role, c in d.cameras.items()
        },
        "pairs": {
            f"{a}-{b}": {
                "shots": p.shots,
                "epipolar_rms_px": p.epipolar_rms_px,
                "epipolar_excess_px": p.epipolar_excess_px,
                "scale_error": p.scale_error,
                "scale_px": p.scale_px,
                "scale_sigma_px": p.scale_sigma_px,
                "focus_response_px": p.focus_response_px,
                "rotation_deg": p.rotation_deg,
                "translation_mm": p.translation_mm,
            }
            for (a, b), p in d.pairs.items()
        },
        "refused": refused,
    }


def checks_of(session: Session, calibration_ids: list[int]) -> dict[int, list[CalibrationCheck]]:
    """The checks of these calibrations, oldest first."""
    out: dict[int, list[CalibrationCheck]] = {i: [] for i in calibration_ids}
    rows = session.scalars(
        select(CalibrationCheck)
        .where(CalibrationCheck.calibration_id.in_(calibration_ids))
        .order_by(CalibrationCheck.created_at, CalibrationCheck.id)
    )
    for c in rows:
        out[c.calibration_id].append(c)
    return out


@dataclass(frozen=True)
class RigHealth:
    """state: ok | watch | drifting | stale | uncalibrated, and the sentence that says why."""

    rig_id: int
    rig_name: str
    state: RigState
    message: str
    active_id: int | None = None
    age_days: float | None = None


def _days(since: datetime, now: datetime) -> float:
    return (now - since).total_seconds() / 86400


def rig_health(
    session: Session, rig: Rig, settings: Settings, now: datetime | None = None
) -> RigHealth:
    """A rig's calibration state: drifting or watch by its active calibration's latest
    check, stale when neither that calibration nor a stable check of it is younger than
    ``calibration_max_age_days``."""
    now = now or utcnow()
    active = session.scalar(
        select(CalibrationSession).where(
            CalibrationSession.rig_id == rig.id, CalibrationSession.is_active
        )
    )
    if active is None:
        return RigHealth(
            rig.id, rig.name, "uncalibrated", f"rig '{rig.name}' has no active calibration"
        )
    checks = checks_of(session, [active.id])[active.id]
    age = _days(active.created_at, now)
    base = RigHealth(rig.id, rig.name, "ok", "", active.id, age)
    # an inconclusive check neither raises nor clears an alarm
    conclusive = [c for c in checks if c.verdict != "inconclusive"]
    last = conclusive[-1] if conclusive else None
    if last is not None and last.verdict in ("drifting", "watch"):
        return replace(
            base,
            state=last.verdict,
            message=f"rig '{rig.name}': calibration {active.id} {last.verdict} at its check of "
            f"{last.created_at:%Y-%m-%d %H:%M} ({last.drift_px:.2f} px against an alarm "
            f"limit of {last.alarm_px:g} px)",
        )
    stable = [c.created_at for c in checks if c.verdict == "stable"]
    confirmed = _days(max(stable), now) if stable else age
    limit = settings.calibration_max_age_days
    if confirmed > limit:
        return replace(
            base,
            state="stale",
            message=f"rig '{rig.name}': calibration {active.id} is {age:.0f} days old and was last "
            f"confirmed {confirmed:.0f} days ago (limit {limit:g} days): check it for drift "
            "or recalibrate",
        )
    return replace(base, message=f"rig '{rig.name}': calibration {active.id}, {age:.0f} days old")
