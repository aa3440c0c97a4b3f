"""run_job(job_id): the one function every dispatch backend runs in a worker process.

load the job -> claim it -> do the work (a measurement pipeline, or a calibration session)
with progress, heartbeat and cancel -> write its rows and the final status in one guarded
transaction -> webhook.
"""

import logging
import math
import threading
import time

import cv2
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.context import Context
from app.db.engine import rows_updated
from app.db.models import Artifact, FeatureResult, Job, RecipeFeature
from app.images import InvalidImage, load_pixels
from app.services import job_lifecycle as lifecycle
from app.services.calibrations import get_calibration, to_measurement
from app.services.job_lifecycle import Claim
from app.services.jobs import get_job
from app.services.recipes import validate_params
from app.services.uploads import record_blob
from app.settings import Settings
from app.viewer.artifacts import ArtifactFile, scene_artifacts
from app.worker.calibration_runner import calibrate
from app.worker.outcome import Outcome
from app.worker.webhooks import deliver_webhook
from measurement.errors import MeasurementError
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, MeasuredFeature
from measurement.progress import Progress
from measurement.tolerance import Tolerance, judge

log = logging.getLogger(__name__)
PROGRESS_INTERVAL_S = 0.25

_context: Context | None = None


def init_context(settings: Settings) -> Context:
    """Set this process's context (called once per worker process)."""
    global _context
    _context = Context.create(settings)
    return _context


def context() -> Context:
    if _context is None:
        return init_context(Settings())
    return _context


class JobCancelled(Exception):
    pass


def _snake(name: str) -> str:
    return "".join("_" + ch.lower() if ch.isupper() else ch for ch in name).lstrip("_")


def run_job(job_id: int, time_limit_errors: tuple[type[Exception], ...] = ()) -> str:
    """Run one job if it is still queued; returns the status it ended in (or 'skipped').

    A job whose runner died is taken over (a message redelivered after a worker loss finds
    it still running). time_limit_errors: what the backend raises inside a job that ran past
    its time limit (Celery's soft limit); the job then fails with code 'time_limit'.
    """
    ctx = context()
    claim = lifecycle.claim(ctx.db, job_id)
    if claim is None and _released(ctx, job_id):
        claim = lifecycle.claim(ctx.db, job_id)
    if claim is None:
        return "skipped"
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(ctx, claim, stop), daemon=True)
    beat.start()
    try:
        status = _execute(ctx, claim, time_limit_errors)
    finally:
        stop.set()
        beat.join()
    if status != "lost":
        deliver_webhook(ctx, job_id)  # first attempt at once; the supervisor retries
    return status


def _released(ctx: Context, job_id: int) -> bool:
    s = ctx.settings
    return job_id in lifecycle.release_orphans(
        ctx.db, lease_seconds=s.lease_seconds, max_attempts=s.max_attempts, job_ids=[job_id]
    )


def _heartbeat(ctx: Context, claim: Claim, stop: threading.Event) -> None:
    while not stop.wait(ctx.settings.heartbeat_seconds):
        try:
            lifecycle.heartbeat(ctx.db, claim)
        except Exception:  # a missed beat is harmless; the lease is many beats long
            log.exception("heartbeat for job %s failed", claim.job_id)


def progress_reporter(ctx: Context, claim: Claim) -> Progress:
    """Throttled progress into the job row; raises JobCancelled when cancel was asked for."""
    last = 0.0

    def progress(fraction: float, stage: str) -> None:
        nonlocal last
        now = time.monotonic()
        if now - last < PROGRESS_INTERVAL_S and fraction < 1.0:
            return
        last = now
        if lifecycle.report_progress(ctx.db, claim, fraction, stage):
            raise JobCancelled()

    return progress


def _execute(ctx: Context, claim: Claim, time_limit_errors: tuple[type[Exception], ...]) -> str:
    try:
        with ctx.db.session() as s:
            kind = s.scalar(select(Job.kind).where(Job.id == claim.job_id))
        work = calibrate if kind == "calibration" else measure
        outcome = work(ctx, claim, progress_reporter(ctx, claim))
        return "succeeded" if _finish(ctx, claim, outcome) else "lost"
    except lifecycle.ClaimLost:
        log.warning("job %s was taken over by another runner; dropping this attempt", claim.job_id)
        return "lost"
    except JobCancelled:
        ok = lifecycle.end_claimed(ctx.db, claim, "cancelled", "cancelled by request", "cancelled")
        return "cancelled" if ok else "lost"
    except time_limit_errors:
        ok = lifecycle.end_claimed(
            ctx.db, claim, "failed", "the job ran past its pipeline's time limit", "time_limit"
        )
        return "failed" if ok else "lost"
    except (MeasurementError, InvalidImage) as exc:
        ok = lifecycle.end_claimed(ctx.db, claim, "failed", str(exc), _snake(type(exc).__name__))
        return "failed" if ok else "lost"
    except Exception as exc:
        log.exception("job %s failed with an internal error", claim.job_id)
        ok = lifecycle.end_claimed(
            ctx.db,
            claim,
            "failed",
            f"internal error: {type(exc).__name__}: {exc}",
            "internal_error",
        )
        return "failed" if ok else "lost"


def _finish(ctx: Context, claim: Claim, outcome: Outcome) -> bool:
    with ctx.db.transaction() as s:
        done = rows_updated(
            s,
            update(Job)
            .where(Job.id == claim.job_id, Job.claim_token == claim.token, Job.status == "running")
            .values(
                **lifecycle.ended(
                    "succeeded",
                    progress=1.0,
                    stage="done",
                    error=None,
                    error_code=None,
                    **outcome.values,
                )
            ),
        )
        if done != 1:
            return False
        outcome.write(s)
    return True


def measure(ctx: Context, claim: Claim, progress: Progress) -> Outcome:
    """Run the job's recipe pipeline; judge each feature against the recipe's tolerance."""
    with ctx.db.session() as s:
        job = get_job(s, claim.job_id)
        recipe = job.recipe
        if recipe is None:
            raise MeasurementError(f"job {job.id} has no recipe")
        pipeline = get_pipeline(recipe.pipeline)
        params = validate_params(pipeline, recipe.params)
        specs = {f.name: f for f in recipe.features}
        calibration = None
        if job.calibration_id is not None:
            calibration = to_measurement(get_calibration(s, job.calibration_id).result or {})
        inputs = [(i.camera_role, i.filename, i.station, i.blob_sha256) for i in job.inputs]
    images = [
        InputImage(role, name, load_pixels(ctx.blobs.path(sha)), station)
        for role, name, station, sha in inputs
    ]
    progress(0.0, "loaded")
    result = pipeline.run(images, calibration, params, progress)
    features = [feature_row(f, specs.get(f.name)) for f in result.features]
    missing = set(specs) - {r.name for r in features}
    if missing:
        raise MeasurementError(f"the pipeline did not measure {sorted(missing)}")
    artifacts = []
    for overlay in result.overlays:
        ok, png = cv2.imencode(".png", overlay.image)
        if not ok:
            raise RuntimeError(f"could not encode overlay {overlay.name}")
        sha = ctx.blobs.put_bytes(png.tobytes())
        artifacts.append(ArtifactFile("overlay", overlay.name, "image/png", sha, len(png)))
    if result.scene is not None:
        artifacts += scene_artifacts(ctx.blobs, claim.job_id, result.scene, features)
    toleranced = [f.passed for f in features if f.passed is not None]
    verdict = None if not toleranced else ("pass" if all(toleranced) else "fail")

    def write(s: Session) -> None:
        for a in artifacts:
            record_blob(s, sha256=a.sha256, size=a.size, media_type=a.media_type)
            s.add(
                Artifact(
                    job_id=claim.job_id,
                    kind=a.kind,
                    name=a.name,
                    media_type=a.media_type,
                    blob_sha256=a.sha256,
                )
            )
        for f in features:
            f.job_id = claim.job_id
            s.add(f)

    return Outcome(
        {
            "verdict": verdict,
            "pipeline_version": pipeline.version,
            "stage_ms": {k: float(v) for k, v in result.stage_ms.items()},
        },
        write,
    )


def _json_safe(value: object) -> float | str:
    if isinstance(value, str):
        return value
    v = float(value)  # type: ignore[arg-type]
    return v if math.isfinite(v) else str(v)


def feature_row(f: MeasuredFeature, spec: RecipeFeature | None) -> FeatureResult:
    """A stored result: the measured value judged against the recipe's tolerance, if any.

    A feature the pipeline reports not measured (a NaN value with the reason in
    details["not_measured"]) is stored without a value and fails its tolerance.
    """
    details = {k: _json_safe(v) for k, v in f.details.items()}
    if not math.isfinite(f.value):
        if "not_measured" not in f.details:
            raise MeasurementError(f"the pipeline produced no finite value for '{f.name}'")
        row = FeatureResult(name=f.name, unit=f.unit, measured=None, details=details)
        if spec is not None:
            row.nominal, row.lower_tol, row.upper_tol = spec.nominal, spec.lower_tol, spec.upper_tol
            row.passed, row.decision = False, "not_measured"
        return row
    u = None if f.uncertainty is None or not math.isfinite(f.uncertainty) else float(f.uncertainty)
    row = FeatureResult(
        name=f.name, unit=f.unit, measured=float(f.value), uncertainty=u, details=details
    )
    if spec is not None:
        natural = f.natural_zero and spec.nominal + spec.lower_tol <= 0
        tolerance = Tolerance(spec.nominal, spec.lower_tol, spec.upper_tol, natural)
        j = judge(float(f.value), u, tolerance)
        row.nominal, row.lower_tol, row.upper_tol = spec.nominal, spec.lower_tol, spec.upper_tol
        row.deviation, row.passed, row.decision = j.deviation, j.passed, j.decision
    return row
