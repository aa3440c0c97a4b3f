"""run_job(job_id): the one function every dispatch backend runs in a worker process.

load the job -> claim it -> do the work its kind maps to in HANDLERS (a measurement
pipeline, a calibration session) with progress, heartbeat and cancel -> write its rows and
the final status in one guarded transaction -> webhook.
"""

import logging
import threading
import time
from collections.abc import Callable

from sqlalchemy import select, update

from app.context import Context
from app.db.engine import rows_updated
from app.db.models import Job
from app.images import InvalidImage
from app.services import job_lifecycle as lifecycle
from app.services.job_lifecycle import Claim
from app.settings import Settings
from app.worker.calibration_runner import calibrate
from app.worker.measure import measure
from app.worker.outcome import Outcome
from app.worker.webhooks import deliver_webhook
from measurement.errors import MeasurementError
from measurement.progress import Progress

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


Handler = Callable[[Context, Claim, Progress], Outcome]
HANDLERS: dict[str, Handler] = {"measurement": measure, "calibration": calibrate}
"""What each kind of job runs; a new kind (a gauge study, a map) adds its handler here."""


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
        work = HANDLERS.get(kind or "")
        if work is None:
            ok = lifecycle.end_claimed(
                ctx.db, claim, "failed", f"no handler for jobs of kind {kind!r}", "unknown_kind"
            )
            return "failed" if ok else "lost"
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
        ok = lifecycle.end_claimed(ctx.db, claim, "failed", str(exc), exc.code)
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
