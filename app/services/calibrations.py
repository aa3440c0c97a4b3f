"""Calibration sessions: import, activation, and conversion for the pipelines."""

import re
from pathlib import Path
from typing import Any, cast

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.db.models import CalibrationSession, CalibrationView, Job, Rig, utcnow
from app.errors import Conflict, NotFound, Unprocessable
from app.services.calibration_codec import from_measurement, to_measurement
from app.services.retirement import refuse_retired
from app.services.rigs import get_rig
from measurement.calibration.mono import DistortionModel, FitOptions
from measurement.calibration.session import checked_targets
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration
from measurement.errors import InvalidInput


def import_calibration(
    session: Session,
    *,
    rig_id: int,
    name: str,
    mode: str,
    camera_model: str,
    target: dict[str, Any],
    result: dict[str, Any],
    activate: bool,
) -> CalibrationSession:
    """Store a calibration computed elsewhere (OpenCV, HALCON, mrcal...) as a finished session."""
    rig = get_rig(session, rig_id)
    refuse_retired(rig)
    roles = {c.role for c in rig.cameras}
    unknown = set(result["cameras"]) - roles
    if unknown:
        raise Unprocessable(
            f"calibration names cameras {sorted(unknown)} that rig '{rig.name}' does not have "
            f"(its cameras: {sorted(roles)})",
            "unknown_camera_role",
        )
    try:
        to_measurement(result)
    except (ValueError, KeyError) as exc:
        raise Unprocessable(
            f"calibration result is not usable: {exc}", "invalid_calibration"
        ) from exc
    for cam in rig.cameras:
        c = result["cameras"].get(cam.role)
        if c and (c["width"], c["height"]) != (cam.width, cam.height):
            raise Unprocessable(
                f"camera '{cam.role}' is {cam.width}x{cam.height} on the rig but "
                f"{c['width']}x{c['height']} in the calibration",
                "camera_size_mismatch",
            )
    cal = CalibrationSession(
        rig_id=rig_id,
        name=name,
        mode=mode,
        camera_model=camera_model,
        target=target,
        source="imported",
        status="succeeded",
        result=result,
    )
    session.add(cal)
    session.flush()
    if activate:
        activate_calibration(session, cal.id)
    return cal


def import_exact(
    session: Session,
    *,
    rig_id: int,
    name: str,
    mode: str,
    camera_model: str,
    calibration: Calibration,
) -> CalibrationSession:
    """A calibration known exactly (a renderer's cameras, for demos and benchmarks),
    imported without a target and made the rig's active one."""
    return import_calibration(
        session,
        rig_id=rig_id,
        name=name,
        mode=mode,
        camera_model=camera_model,
        target={"kind": "unknown", "thickness_mm": 0.0},
        result=from_measurement(calibration),
        activate=True,
    )


def get_calibration(session: Session, calibration_id: int) -> CalibrationSession:
    cal = session.get(CalibrationSession, calibration_id)
    if cal is None:
        raise NotFound(f"calibration {calibration_id} does not exist", "calibration_not_found")
    return cal


def list_calibrations(
    session: Session, rig_id: int | None = None, include_retired: bool = False
) -> list[CalibrationSession]:
    q = select(CalibrationSession).order_by(CalibrationSession.id)
    if not include_retired:
        q = q.where(CalibrationSession.retired_at.is_(None))
    if rig_id is not None:
        q = q.where(CalibrationSession.rig_id == rig_id)
    return list(session.scalars(q))


def activate_calibration(
    session: Session, calibration_id: int, *, accept_poor: str | None = None
) -> CalibrationSession:
    """Make the calibration its rig's active one. One rated poor needs ``accept_poor``, the
    reason to use it all the same, which is recorded; one rated usable is activated with its
    rule recorded as the warning."""
    cal = get_calibration(session, calibration_id)
    refuse_retired(cal)
    # Serialise activations per rig (SQLite: the transaction already holds the write lock).
    session.execute(select(Rig.id).where(Rig.id == cal.rig_id).with_for_update())
    if cal.status != "succeeded":
        raise Conflict(
            f"calibration {cal.id} is {cal.status}; only a finished calibration can be active",
            "calibration_not_ready",
        )
    rule = (cal.quality or {}).get("rule", "")
    note = None
    reason = (accept_poor or "").strip()
    if cal.verdict == "poor":
        if not reason:
            raise Conflict(
                f"calibration {cal.id} is rated poor ({rule}): measurements would rest on it; "
                "recalibrate, or activate it with accept_poor giving the reason (recorded)",
                "calibration_poor",
            )
        note = f"rated poor, activated because: {reason}"
    elif cal.verdict == "usable":
        note = f"rated usable: {rule}"
    session.execute(
        update(CalibrationSession)
        .where(CalibrationSession.rig_id == cal.rig_id, CalibrationSession.id != cal.id)
        .values(is_active=False)
    )
    session.flush()
    cal.is_active = True
    cal.activated_at = utcnow()
    cal.activation_note = note
    session.flush()
    return cal


def resolve_for_job(
    session: Session, *, rig: Rig, calibration_id: int | None
) -> CalibrationSession:
    """The calibration a job on ``rig`` uses: the one named, else the rig's active one."""
    if calibration_id is not None:
        cal = session.get(CalibrationSession, calibration_id)
        if cal is None:
            raise Unprocessable(
                f"calibration {calibration_id} does not exist", "calibration_not_found"
            )
        if cal.rig_id != rig.id:
            raise Unprocessable(
                f"calibration {cal.id} belongs to another rig, not '{rig.name}'",
                "calibration_wrong_rig",
            )
        if cal.status != "succeeded":
            raise Unprocessable(
                f"calibration {cal.id} is {cal.status}, not finished", "calibration_not_ready"
            )
        return cal
    cal = session.scalar(
        select(CalibrationSession).where(
            CalibrationSession.rig_id == rig.id, CalibrationSession.is_active.is_(True)
        )
    )
    if cal is None:
        raise Unprocessable(
            f"rig '{rig.name}' has no active calibration: import or compute one and activate "
            "it, or name one with calibration_id",
            "missing_calibration",
        )
    return cal


def target_spec(target: dict[str, Any]) -> TargetSpec:
    """The stored or posted target as the library's spec; 422 ``invalid_target`` if not one."""
    try:
        return TargetSpec(**target)
    except (InvalidInput, TypeError) as exc:
        raise Unprocessable(f"invalid target: {exc}", "invalid_target") from exc


def fit_options(
    options: dict[str, Any], camera_model: str, roles: list[str], mode: str
) -> tuple[FitOptions, dict[str, DistortionModel]]:
    """The stored options as the library's, with each camera's model; 422
    ``invalid_options`` where a camera's model cannot hold them or a role is not the rig's."""
    models = {r: options.get("camera_models", {}).get(r, camera_model) for r in roles}
    unknown = set(options.get("camera_models", {})) - set(roles)
    if unknown:
        raise Unprocessable(
            f"camera_models names {', '.join(sorted(unknown))}, not a camera of the rig "
            f"({', '.join(roles)})",
            "invalid_options",
        )
    if mode in ("stereo", "multi") and len({m == "fisheye" for m in models.values()}) > 1:
        raise Unprocessable(
            "fisheye and pinhole models cannot be mixed in one rig's calibration (the pairs "
            "are solved with one lens family)",
            "invalid_options",
        )
    fit = FitOptions(
        bool(options.get("fix_principal_point", False)),
        bool(options.get("fix_aspect_ratio", False)),
        tuple(options.get("zero", ())),
    )
    for role, model in models.items():
        try:
            fit.checked(cast(DistortionModel, model))
        except InvalidInput as exc:
            raise Unprocessable(f"camera '{role}': {exc}", "invalid_options") from exc
    return fit, cast(dict[str, DistortionModel], models)


def create_session(
    session: Session,
    *,
    rig_id: int,
    name: str,
    mode: str,
    camera_model: str,
    target: dict[str, Any],
    options: dict[str, Any] | None = None,
    extra_targets: list[dict[str, Any]] | None = None,
) -> CalibrationSession:
    """A draft session, to which views are added before it is run; options: FitOptionsIn's
    fields, checked against each camera's model."""
    rig = get_rig(session, rig_id)
    refuse_retired(rig)
    try:
        checked_targets([target_spec(t) for t in (target, *(extra_targets or []))])
    except InvalidInput as exc:
        raise Unprocessable(f"invalid targets: {exc}", "invalid_target") from exc
    options = options or {}
    fit_options(options, camera_model, [c.role for c in rig.cameras], mode)
    if mode in ("stereo", "multi") and len(rig.cameras) < 2:
        raise Unprocessable(
            f"{mode} calibration needs a rig with 2 or more cameras; "
            f"'{rig.name}' has {len(rig.cameras)}",
            "rig_too_small",
        )
    cal = CalibrationSession(
        rig_id=rig_id,
        name=name,
        mode=mode,
        camera_model=camera_model,
        target=target,
        extra_targets=extra_targets or [],
        options=options,
        source="computed",
        status="draft",
    )
    session.add(cal)
    session.flush()
    return cal


def _tokens(filename: str) -> list[str]:
    return [t for t in re.split(r"[_\-. ]+", Path(filename).stem) if t]


def role_of(filename: str, roles: list[str]) -> str | None:
    """The camera role a file name carries: as a word of its own (view03_left.png) or as
    its prefix (left03.png), longest role first."""
    words = [t.lower() for t in _tokens(filename)]
    by_length = sorted(roles, key=len, reverse=True)
    for role in by_length:
        if role.lower() in words:
            return role
    stem = Path(filename).stem.lower()
    return next((r for r in by_length if stem.startswith(r.lower())), None)


def camera_role(filename: str, given: str | None, rig_roles: list[str]) -> str:
    """The camera that took an uploaded image: the role sent with it, else the only camera,
    else the role its file name carries; 422 ``unknown_camera_role`` if none of the rig's."""
    role = (
        given
        if given is not None
        else (rig_roles[0] if len(rig_roles) == 1 else role_of(filename, rig_roles))
    )
    if role is None or role not in rig_roles:
        raise Unprocessable(
            f"cannot tell which camera took '{filename}': name files after the camera "
            f"role ({', '.join(rig_roles)}), e.g. '{rig_roles[0]}01.png', or send roles",
            "unknown_camera_role",
        )
    return role


def view_key(filename: str, role: str, index_in_role: int) -> str:
    """What pairs views across cameras: the file name without its role (left03.png and
    right03.png share '03', view03_left.png and view03_right.png 'view03'), or the upload
    order when nothing is left."""
    tokens = _tokens(filename)
    words = [t for t in tokens if t.lower() != role.lower()]
    if len(words) < len(tokens):
        return "_".join(words) or f"#{index_in_role}"
    stem = Path(filename).stem
    rest = stem[len(role) :].strip("_-. ") if stem.lower().startswith(role.lower()) else ""
    return rest or f"#{index_in_role}"


def session_targets(cal: CalibrationSession) -> tuple[TargetSpec, ...]:
    """The session's targets: ``target``, then ``extra_targets``; a view names one by index."""
    specs = [target_spec(t) for t in (cal.target, *cal.extra_targets)]
    try:
        return checked_targets(specs)
    except InvalidInput as exc:
        raise Unprocessable(f"invalid targets: {exc}", "invalid_target") from exc


def add_views(
    session: Session,
    cal: CalibrationSession,
    images: list[tuple[str, str]],
    roles: list[str] | None,
    targets: list[int] | None = None,
) -> list[CalibrationView]:
    """images: (file name, blob hash). roles: one per image, or None to read the role from
    each file name's prefix (a one-camera rig needs neither)."""
    refuse_retired(cal)
    if cal.status != "draft":
        raise Conflict(
            f"calibration {cal.id} is {cal.status}; views can only be added to a "
            "draft (create a new session to recalibrate)",
            "calibration_not_draft",
        )
    rig_roles = [c.role for c in get_rig(session, cal.rig_id).cameras]
    if roles is not None and len(roles) != len(images):
        raise Unprocessable(f"got {len(roles)} roles for {len(images)} images", "roles_mismatch")
    if targets is not None and len(targets) != len(images):
        raise Unprocessable(
            f"got {len(targets)} targets for {len(images)} images", "targets_mismatch"
        )
    start = len(cal.views)
    added = []
    seen = {v.blob_sha256: v.filename for v in cal.views}
    for k, (filename, sha) in enumerate(images):
        if sha in seen:
            raise Unprocessable(
                f"'{filename}' is the same image as '{seen[sha]}' (identical content): a view "
                "counted twice makes the calibration look surer than it is; upload each view "
                "once (no view of this upload was added)",
                "duplicate_image",
            )
        seen[sha] = filename
        role = camera_role(filename, None if roles is None else roles[k], rig_roles)
        mine = [v for v in cal.views if v.camera_role == role]
        key = view_key(filename, role, len(mine))
        if key in {view_key(v.filename, role, n) for n, v in enumerate(mine)}:
            raise Unprocessable(
                f"'{filename}' pairs as view '{key}' of camera '{role}', which that camera "
                "already has: give each view its own name",
                "duplicate_view",
            )
        shows = 0 if targets is None else targets[k]
        if not 0 <= shows <= len(cal.extra_targets):
            raise Unprocessable(
                f"'{filename}' names target {shows}; the session has targets 0 to "
                f"{len(cal.extra_targets)} (0: its target, then extra_targets)",
                "unknown_target",
            )
        view = CalibrationView(
            index=start + k,
            camera_role=role,
            filename=filename,
            blob_sha256=sha,
            target_index=shows,
        )
        cal.views.append(view)
        added.append(view)
    session.flush()
    return added


def start_run(session: Session, cal: CalibrationSession) -> Job:
    """Queue the job that computes ``cal`` (the caller commits, then dispatches)."""
    refuse_retired(cal)
    if cal.status not in ("draft", "failed"):
        raise Conflict(
            f"calibration {cal.id} is {cal.status}; only a draft or failed session can be run",
            "calibration_not_draft",
        )
    roles = [c.role for c in get_rig(session, cal.rig_id).cameras]
    session_targets(cal)  # a row edited since it was created is refused here, not in the job
    least = fit_options(cal.options, cal.camera_model, roles, cal.mode)[0].min_views
    counts = {r: 0 for r in roles}
    for v in cal.views:
        counts[v.camera_role] += 1
    needed = (
        counts
        if cal.mode in ("stereo", "multi")
        else {r: n for r, n in counts.items() if n} or counts
    )
    short = {r: n for r, n in needed.items() if n < least}
    if short:
        have = ", ".join(f"{r}: {n}" for r, n in short.items())
        raise Unprocessable(
            f"calibration {cal.id} needs at least {least} views per "
            f"camera (has {have}): upload more views first",
            "too_few_views",
        )
    cal.status = "queued"
    job = Job(kind="calibration", rig_id=cal.rig_id, calibration_id=cal.id)
    session.add(job)
    session.flush()
    return job


def latest_job(session: Session, calibration_id: int) -> Job | None:
    return session.scalar(
        select(Job)
        .where(Job.kind == "calibration", Job.calibration_id == calibration_id)
        .order_by(Job.id.desc())
        .limit(1)
    )
