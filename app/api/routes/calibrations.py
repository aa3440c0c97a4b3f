import json
from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, Query, UploadFile, status
from fastapi.responses import Response
from sqlalchemy.orm import Session

from app.api.deps import CtxDep, SessionDep, SupervisorDep
from app.api.routes.retirement import add_retirement_routes
from app.api.schemas import (
    ActivateIn,
    CalibrationCheckOut,
    CalibrationCompareOut,
    CalibrationImport,
    CalibrationIn,
    CalibrationOut,
    CameraDifferenceOut,
    CameraGuideOut,
    TargetCheckOut,
    TargetIn,
)
from app.calibration_files import from_yaml, to_yaml
from app.db.models import CalibrationSession
from app.errors import Conflict, Unprocessable
from app.services import calibrations
from app.services.calibration_checks import Upload, checks_of, run_check
from app.services.calibration_compare import compare_calibrations
from app.services.capture_guide import session_guide
from app.services.rigs import get_rig
from app.services.submission import submit_calibration_run
from app.services.target_check import check_target, data_url
from app.services.uploads import StoredImage, record_image, store_image_file

router = APIRouter(prefix="/calibrations", tags=["calibrations"])


def calibration_out(s: Session, cal: CalibrationSession) -> CalibrationOut:
    job = calibrations.latest_job(s, cal.id)
    last = (
        None
        if job is None
        else {
            "id": job.id,
            "status": job.status,
            "progress": job.progress,
            "stage": job.stage,
            "error": job.error,
        }
    )
    return CalibrationOut.model_validate(cal).model_copy(update={"last_job": last})


@router.post("", status_code=status.HTTP_201_CREATED)
def create_calibration(body: CalibrationIn, ctx: CtxDep) -> CalibrationOut:
    """A draft session for a rig: target and camera model; then upload views and run it."""
    with ctx.db.transaction() as s:
        cal = calibrations.create_session(
            s,
            rig_id=body.rig_id,
            name=body.name,
            mode=body.mode,
            camera_model=body.camera_model,
            target=body.target.model_dump(),
            options=body.options.model_dump(),
            extra_targets=[t.model_dump() for t in body.extra_targets],
        )
        return calibration_out(s, cal)


@router.post("/{calibration_id}/views", status_code=status.HTTP_201_CREATED)
def upload_views(
    calibration_id: int,
    ctx: CtxDep,
    images: Annotated[list[UploadFile], File(description="Target images")],
    roles: Annotated[
        list[str] | None,
        Form(
            description="Camera role per image; default: from the file name's prefix "
            "(left03.png, right03.png are one stereo view)"
        ),
    ] = None,
    targets: Annotated[
        list[int] | None,
        Form(description="Target per image, by index (0: the session's target); default 0"),
    ] = None,
) -> CalibrationOut:
    """Add views to a draft session. An image that is not one, or is not the size of its
    camera, is refused alone (``refused`` in the answer names it and why) and the others
    are added; naming problems (an unknown camera, a view twice) refuse the whole upload."""
    if roles is not None and len(roles) != len(images):
        raise Unprocessable(f"got {len(roles)} roles for {len(images)} images", "roles_mismatch")
    if targets is not None and len(targets) != len(images):
        raise Unprocessable(
            f"got {len(targets)} targets for {len(images)} images", "targets_mismatch"
        )
    stored: list[tuple[int, StoredImage]] = []
    refused: list[dict[str, str]] = []
    for k, f in enumerate(images):
        name = f.filename or f"view{k}"
        try:
            stored.append((k, store_image_file(ctx.blobs, ctx.settings, f.file, name)))
        except Unprocessable as exc:
            refused.append({"filename": name, "code": exc.code, "detail": str(exc)})
    with ctx.db.transaction() as s:
        cal = calibrations.get_calibration(s, calibration_id)
        cameras = {c.role: c for c in get_rig(s, cal.rig_id).cameras}
        accepted = []
        for k, img in stored:
            role = calibrations.camera_role(
                img.filename, None if roles is None else roles[k], list(cameras)
            )
            cam = cameras[role]
            if (img.info.width, img.info.height) != (cam.width, cam.height):
                refused.append(
                    {
                        "filename": img.filename,
                        "code": "image_size_mismatch",
                        "detail": f"'{img.filename}' is {img.info.width}x{img.info.height} "
                        f"pixels but camera '{cam.role}' is {cam.width}x{cam.height}",
                    }
                )
                continue
            accepted.append((k, img, role))
        if not accepted:
            raise Unprocessable(
                "no image of this upload was added: " + "; ".join(r["detail"] for r in refused),
                refused[0]["code"] if refused else "no_images",
            )
        for _, img, _ in accepted:
            record_image(s, img)
        calibrations.add_views(
            s,
            cal,
            [(i.filename, i.sha256) for _, i, _ in accepted],
            [r for _, _, r in accepted],
            None if targets is None else [targets[k] for k, _, _ in accepted],
        )
        return calibration_out(s, cal).model_copy(update={"refused": refused})


@router.post("/{calibration_id}/run", status_code=status.HTTP_202_ACCEPTED)
def run_calibration(calibration_id: int, ctx: CtxDep, supervisor: SupervisorDep) -> CalibrationOut:
    """Compute the session as a job; follow it in ``last_job`` (or /api/v1/jobs/{id})."""
    dispatch = supervisor.dispatcher.submit if supervisor is not None else None
    submit_calibration_run(ctx.db, calibration_id, dispatch)
    with ctx.db.session() as s:
        return calibration_out(s, calibrations.get_calibration(s, calibration_id))


@router.post("/import", status_code=status.HTTP_201_CREATED)
def import_calibration(body: CalibrationImport, ctx: CtxDep) -> CalibrationOut:
    """Store a calibration computed elsewhere (intrinsics per camera, reference planes)."""
    with ctx.db.transaction() as s:
        cal = calibrations.import_calibration(
            s,
            rig_id=body.rig_id,
            name=body.name,
            mode=body.mode,
            camera_model=body.camera_model,
            target=body.target.model_dump(),
            result=body.result.model_dump(),
            activate=body.activate,
        )
        return calibration_out(s, cal)


@router.post("/import-yaml", status_code=status.HTTP_201_CREATED)
def import_calibration_yaml(
    ctx: CtxDep,
    rig_id: Annotated[int, Form()],
    name: Annotated[str, Form(min_length=1, max_length=200)],
    file: Annotated[UploadFile, File(description="OpenCV FileStorage YAML")],
    activate: Annotated[bool, Form()] = False,
) -> CalibrationOut:
    """Import OpenCV FileStorage YAML (camera_matrix, distortion_coefficients, image_width,
    image_height; role-prefixed for several cameras)."""
    text = file.file.read(1_000_000).decode("utf-8", errors="replace")
    with ctx.db.transaction() as s:
        roles = [c.role for c in get_rig(s, rig_id).cameras]
        try:
            result = from_yaml(text, roles)
        except ValueError as exc:
            raise Unprocessable(f"'{file.filename}': {exc}", "invalid_calibration") from exc
        cal = calibrations.import_calibration(
            s,
            rig_id=rig_id,
            name=name,
            mode="mono" if len(roles) == 1 else "multi",
            camera_model=next(iter(result["cameras"].values()))["model"],
            target={},
            result=result,
            activate=activate,
        )
        return calibration_out(s, cal)


@router.post("/detect")
def check_target_in_image(
    ctx: CtxDep,
    image: Annotated[UploadFile, File(description="One capture to check")],
    target: Annotated[
        str, Form(description="The target, as in POST /calibrations (JSON); default 9 x 6")
    ] = "{}",
) -> TargetCheckOut:
    """Is the target found in this image, and where: a check of a capture before it goes
    into a calibration (the same detection and checks a session runs). Nothing is stored."""
    try:
        spec = TargetIn.model_validate_json(target).model_dump()
    except ValueError as exc:
        raise Unprocessable(f"invalid target: {exc}", "invalid_target") from exc
    found = check_target(ctx.blobs, ctx.settings, image.file, image.filename or "image", spec)
    return TargetCheckOut(
        found=found.points is not None,
        points_px=[] if found.points is None else found.points.tolist(),
        sharpness=found.sharpness,
        reason=found.reason,
        detail=found.detail,
        overlay=data_url(found.overlay_png),
    )


@router.get("/{calibration_id}/guide")
def capture_guide(calibration_id: int, ctx: CtxDep) -> list[CameraGuideOut]:
    """Guided capture: per camera, what the views uploaded so far cover of the image, how
    they are tilted, and where the next view should go (the target is found in each view
    once; ``pending`` views are left for the next request)."""
    with ctx.db.transaction() as s:
        guides = session_guide(s, ctx.blobs, calibrations.get_calibration(s, calibration_id))
        return [
            CameraGuideOut(
                role=role,
                views=g.guide.views,
                pending=g.pending,
                not_found=g.not_found,
                coverage=g.guide.coverage,
                coverage_grid=g.guide.coverage_grid.tolist(),
                tilts_deg=list(g.guide.tilts_deg),
                leans=list(g.guide.leans),
                next_region=g.guide.next_region,
                next_box=g.guide.next_box,
                next_lean=g.guide.next_lean,
                done=g.guide.done,
                advice=g.guide.advice,
            )
            for role, g in guides.items()
        ]


@router.post("/{calibration_id}/checks", status_code=status.HTTP_201_CREATED)
def check_calibration(
    calibration_id: int,
    ctx: CtxDep,
    images: Annotated[list[UploadFile], File(description="A few views of the target, now")],
    roles: Annotated[
        list[str] | None,
        Form(description="Camera role per image; default: from the file name, as for views"),
    ] = None,
) -> CalibrationCheckOut:
    """Check the calibration for drift: a few views of its target taken now (3 or more per
    camera; both images of a shot for a pair, named alike) against it. Per camera the
    views' reprojection with the calibration held and a refit of fx, fy, cx, cy (how far it
    moves the pixels, with its sigma); per pair the epipolar error. The verdict uses the
    alarm limit ``drift_alarm_px``; the check and its images are kept in the rig's history."""
    if roles is not None and len(roles) != len(images):
        raise Unprocessable(f"got {len(roles)} roles for {len(images)} images", "roles_mismatch")
    uploads = [
        Upload(f.file, f.filename or f"check{k}", None if roles is None else roles[k])
        for k, f in enumerate(images)
    ]
    with ctx.db.transaction() as s:
        check = run_check(s, ctx.blobs, ctx.settings, calibration_id, uploads)
        return CalibrationCheckOut.model_validate(check)


@router.get("/{calibration_id}/checks")
def list_checks(calibration_id: int, session: SessionDep) -> list[CalibrationCheckOut]:
    """The calibration's drift checks, oldest first."""
    calibrations.get_calibration(session, calibration_id)
    found = checks_of(session, [calibration_id])[calibration_id]
    return [CalibrationCheckOut.model_validate(c) for c in found]


@router.get("")
def list_calibrations(
    session: SessionDep, rig_id: int | None = None, include_retired: bool = False
) -> list[CalibrationOut]:
    found = calibrations.list_calibrations(session, rig_id, include_retired)
    return [calibration_out(session, c) for c in found]


@router.get("/{calibration_id}")
def get_calibration(calibration_id: int, session: SessionDep) -> CalibrationOut:
    return calibration_out(session, calibrations.get_calibration(session, calibration_id))


@router.get("/{calibration_id}/export")
def export_calibration(
    calibration_id: int, session: SessionDep, format: Literal["yaml", "json"] = "yaml"
) -> Response:
    """The result as OpenCV FileStorage YAML or as JSON (the stored result, which
    ``/import`` takes back), each with its provenance: the session's id and name, verdict
    and rule, each camera's RMS; the covariance of each camera's parameters where known."""
    cal = calibrations.get_calibration(session, calibration_id)
    if cal.result is None:
        raise Conflict(
            f"calibration {cal.id} is {cal.status}: it has no result yet", "calibration_not_ready"
        )
    name = f"calibration-{cal.id}.{'yml' if format == 'yaml' else 'json'}"
    quality = cal.quality or {}
    provenance = {
        "calibration_id": cal.id,
        "calibration_name": cal.name,
        "verdict": cal.verdict,
        "rule": quality.get("rule"),
        "rms_px": {r: c.get("rms_px") for r, c in quality.get("cameras", {}).items()},
    }
    body = (
        to_yaml(cal.result, provenance)
        if format == "yaml"
        else json.dumps({**cal.result, "provenance": provenance}, indent=1)
    )
    return Response(
        body,
        media_type="application/x-yaml" if format == "yaml" else "application/json",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get("/{calibration_id}/compare")
def compare_calibration(
    calibration_id: int,
    session: SessionDep,
    other: Annotated[int, Query(description="The calibration to compare against this one")],
    fit_rotation: Annotated[bool, Query(description="Take out the best-fitting rotation")] = True,
    fit_radius: Annotated[
        float,
        Query(gt=0, le=1, description="Fit the rotation within this fraction of the half diagonal"),
    ] = 1.0,
) -> CalibrationCompareOut:
    """How far ``other`` moves each pixel against this calibration, camera by camera (mrcal's
    projection difference): each pixel's ray by this one, projected by the other, after the
    rotation that best maps one's rays onto the other's (a turn of the camera frame changes
    nothing measured). Zero for identical calibrations."""
    diffs = compare_calibrations(
        session, calibration_id, other, fit_rotation=fit_rotation, fit_radius=fit_radius
    )
    return CalibrationCompareOut(
        first=calibration_id,
        second=other,
        fit_rotation=fit_rotation,
        fit_radius=fit_radius,
        cameras=[
            CameraDifferenceOut(
                role=role,
                width=d.width,
                height=d.height,
                rotation_deg=d.rotation_deg,
                rms_px=d.rms_px,
                max_px=d.max_px,
                x=d.x.tolist(),
                y=d.y.tolist(),
                dx=d.difference[..., 0].tolist(),
                dy=d.difference[..., 1].tolist(),
            )
            for role, d in diffs.items()
        ],
    )


@router.post("/{calibration_id}/activate", responses={409: {"description": "Rated poor"}})
def activate_calibration(
    calibration_id: int, ctx: CtxDep, body: ActivateIn | None = None
) -> CalibrationOut:
    """Make this the rig's active calibration: jobs use it unless they name another.

    One rated poor is refused (409, code ``calibration_poor``) unless ``accept_poor`` gives
    the reason to use it all the same; the reason, or for one rated usable its rule, is
    recorded as ``activation_note``."""
    accept = body.accept_poor if body is not None else None
    with ctx.db.transaction() as s:
        cal = calibrations.activate_calibration(s, calibration_id, accept_poor=accept)
        return calibration_out(s, cal)


add_retirement_routes(
    router,
    "",
    "calibration_id",
    "calibration",
    calibrations.get_calibration,
    calibration_out,
    CalibrationOut,
)
