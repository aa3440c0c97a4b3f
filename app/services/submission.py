"""Submitting work: store the job, commit, then hand its id to the dispatcher, so a job is
never dispatched before it exists and never exists without being offered (a crash between
the two leaves it queued; the supervisor's sweep offers it again)."""

from collections.abc import Callable

from sqlalchemy.exc import IntegrityError

from app.db.engine import Database
from app.errors import Unprocessable
from app.services import calibrations, jobs
from app.services.jobs import JobRequest

Dispatch = Callable[[int], None]
"""Offers a committed job to the workers (the dispatcher's submit; none: the sweep will)."""


def submit_job(
    db: Database, req: JobRequest, idempotency_key: str | None, dispatch: Dispatch | None
) -> tuple[int, bool]:
    """The job's id and whether it is new: a repeated Idempotency-Key with the same body
    finds the job made the first time (Conflict with another body)."""
    fingerprint = req.fingerprint()
    for _ in range(2):
        try:
            with db.transaction() as s:
                existing = (
                    jobs.find_idempotent(s, idempotency_key, fingerprint)
                    if idempotency_key
                    else None
                )
                if existing is not None:
                    return existing.id, False
                job_id = jobs.create_job(s, req, idempotency_key=idempotency_key).id
            break
        except IntegrityError:  # the same key committed by a concurrent request: look again
            if idempotency_key is None:
                raise
    else:
        raise Unprocessable("could not store the job", "conflict_retry")
    if dispatch is not None:
        dispatch(job_id)
    return job_id, True


def submit_calibration_run(db: Database, calibration_id: int, dispatch: Dispatch | None) -> int:
    """Queue the job that computes the calibration session; returns the job's id."""
    with db.transaction() as s:
        job_id = calibrations.start_run(s, calibrations.get_calibration(s, calibration_id)).id
    if dispatch is not None:
        dispatch(job_id)
    return job_id
