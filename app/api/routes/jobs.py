from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, BackgroundTasks, File, Form, Header, Query, Response, UploadFile
from fastapi.responses import FileResponse

from app.api.deps import CtxDep, SessionDep, SupervisorDep
from app.api.schemas import JobDetailOut, JobIn, JobMeta, JobPage
from app.api.serializers import job_detail, job_out
from app.context import Context
from app.db.models import JobStatus
from app.errors import NotFound, Unprocessable
from app.services import jobs
from app.services.jobs import FileRef, InputRef, JobFilter, JobRequest
from app.services.rigs import get_rig
from app.services.submission import submit_job
from app.services.uploads import record_file, record_image, store_file, store_image_file
from app.worker.supervisor import Supervisor
from app.worker.webhooks import deliver_webhook

router = APIRouter(prefix="/jobs", tags=["jobs"])
IdempotencyKey = Annotated[
    str | None,
    Header(
        max_length=200,
        description="Same key + same body returns the same job; same key + another body is 409",
    ),
]


def _submit(
    ctx: Context,
    supervisor: Supervisor | None,
    req: JobRequest,
    key: str | None,
    response: Response,
) -> JobDetailOut:
    dispatch = supervisor.dispatcher.submit if supervisor is not None else None
    with ctx.db.session() as s:  # the files are read here, outside the write transaction
        jobs.check_files(s, ctx.blobs, req)
    job_id, created = submit_job(ctx.db, req, key, dispatch)
    response.status_code = 201 if created else 200
    with ctx.db.session() as s:
        return job_detail(jobs.get_job(s, job_id))


@router.post("", status_code=201, responses={200: {"description": "Idempotent repeat"}})
def create_job(
    body: JobIn,
    ctx: CtxDep,
    supervisor: SupervisorDep,
    response: Response,
    idempotency_key: IdempotencyKey = None,
) -> JobDetailOut:
    """A job on images (and files) uploaded before (``POST /api/v1/blobs``), referenced by
    hash: an input of kind ``image`` names its camera role; one of a file kind the recipe's
    pipeline takes (``GET /api/v1/pipelines``: needs.files), e.g. ``robot_log``, gives no
    role."""
    req = JobRequest(
        recipe_id=body.recipe_id,
        rig_id=body.rig_id,
        inputs=tuple(
            InputRef(i.sha256, i.role, i.filename, i.group, i.timestamp_s)
            for i in body.inputs
            if i.kind == "image"
        ),
        files=tuple(
            FileRef(i.sha256, i.kind, i.filename) for i in body.inputs if i.kind != "image"
        ),
        **_meta(body),
    )
    return _submit(ctx, supervisor, req, idempotency_key, response)


def _meta(meta: JobMeta) -> dict[str, Any]:
    d = meta.model_dump(include=set(JobMeta.model_fields))
    d["webhook_url"] = str(meta.webhook_url) if meta.webhook_url else None
    return d


@router.post("/upload", status_code=201, responses={200: {"description": "Idempotent repeat"}})
def create_job_with_images(
    ctx: CtxDep,
    supervisor: SupervisorDep,
    response: Response,
    recipe_id: Annotated[int, Form()],
    rig_id: Annotated[int, Form()],
    images: Annotated[list[UploadFile], File(description="The job's input images")],
    meta: Annotated[JobMeta, Form()],
    roles: Annotated[
        list[str] | None,
        Form(
            description="Camera role of each image, in order; may be left out for a "
            "single-camera rig"
        ),
    ] = None,
    groups: Annotated[
        list[int] | None,
        Form(
            description="Group of each image, in order: its station for a multi-station "
            "pipeline (hole_array: the part moved between stations), its frame for a "
            "sequence (left out: each camera's images in the order given)"
        ),
    ] = None,
    stations: Annotated[
        list[int] | None, Form(deprecated=True, description="The former name of groups")
    ] = None,
    timestamps: Annotated[
        list[float] | None, Form(description="When each image was taken, seconds, in order")
    ] = None,
    files: Annotated[
        list[UploadFile] | None,
        File(
            description="Files the recipe's pipeline takes besides its images (GET "
            "/pipelines: needs.files), e.g. a robot's TCP log; each with its kind in "
            "file_kinds"
        ),
    ] = None,
    file_kinds: Annotated[
        list[str] | None,
        Form(description="The kind of each file, in order (e.g. robot_log); one per file"),
    ] = None,
    idempotency_key: IdempotencyKey = None,
) -> JobDetailOut:
    """A job with its images in the same multipart request, and the files its pipeline takes
    besides them (``files``, each with its kind in ``file_kinds``: at most one of each kind
    the pipeline declares; checked by the pipeline before the job is made)."""
    if len(files or []) != len(file_kinds or []):
        raise Unprocessable(
            f"got {len(file_kinds or [])} file_kinds for {len(files or [])} files: give one "
            "kind per file",
            "file_kinds_mismatch",
        )
    if groups is not None and stations is not None:
        raise Unprocessable("give groups or stations (its former name), not both", "groups_twice")
    groups = groups if groups is not None else stations
    for name, given in (("roles", roles), ("groups", groups), ("timestamps", timestamps)):
        if given is not None and len(given) != len(images):
            raise Unprocessable(
                f"got {len(given)} {name} for {len(images)} images: give one per image",
                f"{name}_mismatch",
            )
    if roles is None:
        with ctx.db.session() as s:
            try:
                rig = get_rig(s, rig_id)
            except NotFound as exc:
                raise Unprocessable(exc.detail, exc.code) from exc
            if len(rig.cameras) != 1:
                raise Unprocessable(
                    f"rig '{rig.name}' has {len(rig.cameras)} cameras: give a role per image",
                    "roles_required",
                )
            roles = [rig.cameras[0].role] * len(images)
    stored = [
        store_image_file(ctx.blobs, ctx.settings, f.file, f.filename or f"image{i}")
        for i, f in enumerate(images)
    ]
    stored_files = [
        store_file(ctx.blobs, ctx.settings, f.file, f.filename or kind)
        for f, kind in zip(files or [], file_kinds or [], strict=True)
    ]
    with ctx.db.transaction() as s:
        for img in stored:
            record_image(s, img)
        for file in stored_files:
            record_file(s, file)
    none: list[None] = [None] * len(stored)
    req = JobRequest(
        recipe_id=recipe_id,
        rig_id=rig_id,
        inputs=tuple(
            InputRef(i.sha256, r, i.filename, g, t)
            for i, r, g, t in zip(stored, roles, groups or none, timestamps or none, strict=True)
        ),
        files=tuple(
            FileRef(f.sha256, kind, f.filename)
            for f, kind in zip(stored_files, file_kinds or [], strict=True)
        ),
        **_meta(meta),
    )
    return _submit(ctx, supervisor, req, idempotency_key, response)


@router.get("")
def list_jobs(
    session: SessionDep,
    status: JobStatus | None = None,
    recipe_id: int | None = None,
    recipe: Annotated[str | None, Query(description="Recipe name, any version")] = None,
    part_serial: str | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> JobPage:
    """Newest first."""
    flt = JobFilter(status, recipe_id, recipe, part_serial, created_after, created_before)
    rows, total = jobs.list_jobs(session, flt, limit=limit, offset=offset)
    return JobPage(items=[job_out(j) for j in rows], total=total, limit=limit, offset=offset)


@router.get("/{job_id}")
def get_job(job_id: int, session: SessionDep) -> JobDetailOut:
    return job_detail(jobs.get_job(session, job_id))


@router.post("/{job_id}/cancel")
def cancel_job(job_id: int, ctx: CtxDep, background: BackgroundTasks) -> JobDetailOut:
    """Queued jobs end at once; running ones stop at their next progress report."""
    with ctx.db.transaction() as s:
        job = jobs.cancel_job(s, job_id)
        status = job.status
    if status == "cancelled":
        background.add_task(deliver_webhook, ctx, job_id)
    with ctx.db.session() as s:
        return job_detail(jobs.get_job(s, job_id))


@router.get("/{job_id}/artifacts/{artifact_id}", response_class=FileResponse)
def download_artifact(
    job_id: int, artifact_id: int, session: SessionDep, ctx: CtxDep
) -> FileResponse:
    job = jobs.get_job(session, job_id)
    art = next((a for a in job.artifacts if a.id == artifact_id), None)
    if art is None:
        raise NotFound(f"job {job_id} has no artifact {artifact_id}", "artifact_not_found")
    return FileResponse(
        ctx.blobs.path(art.blob_sha256), media_type=art.media_type, filename=art.name
    )
