"""Job state transitions that runners and supervisors make, each one guarded in the database.

Every transition is a single UPDATE whose WHERE clause states what must still hold (status,
claim token), so concurrent actors cannot both win: a runner claims a queued job with
``WHERE status = 'queued'``; results are written only together with the final status and
only while the claim token is still the runner's; a supervisor releases a dead runner's job
only if that same claim still holds.
"""

import os
import socket
import uuid
from collections.abc import Collection
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

import psutil
from sqlalchemy import ColumnElement, case, select, true, update
from sqlalchemy.orm import Session

from app.db.engine import Database, rows_updated
from app.db.models import CalibrationSession, Job, JobStatus, utcnow

# psutil derives a start time from the boot time, which moves with clock steps (NTP): a
# pid whose start time is within this of the recorded one is the same process
SAME_START_S = 5.0


def _start_time(pid: int) -> float | None:
    """The process's start time (seconds since the epoch, from psutil on every platform), to
    tell a reused pid apart; None when no process has that pid or it has exited (a zombie).
    Raises psutil.Error when this host cannot tell (access denied)."""
    try:
        process = psutil.Process(pid)
        if process.status() == psutil.STATUS_ZOMBIE:
            return None
        return process.create_time()
    except psutil.NoSuchProcess:  # psutil.ZombieProcess included
        return None


def worker_name(pid: int | None = None) -> str:
    """host:pid:start-time of the runner process."""
    pid = pid or os.getpid()
    try:
        start = _start_time(pid)
    except psutil.Error:
        start = None
    return f"{socket.gethostname()}:{pid}:{'?' if start is None else f'{start:.2f}'}"


def ended(status: JobStatus, **values: Any) -> dict[str, Any]:
    """Values for a final transition; queues the webhook where the job has one."""
    return {
        "status": status,
        "finished_at": utcnow(),
        "webhook_status": case((Job.webhook_url.is_not(None), "pending"), else_=Job.webhook_status),
        **values,
    }


@dataclass(frozen=True)
class Claim:
    job_id: int
    token: str


class ClaimLost(Exception):
    """Another actor took the job over (it was released as orphaned or finished)."""


def claim(db: Database, job_id: int) -> Claim | None:
    token = uuid.uuid4().hex
    now = utcnow()
    with db.transaction() as s:
        taken = rows_updated(
            s,
            update(Job)
            .where(Job.id == job_id, Job.status == "queued", Job.cancel_requested.is_(False))
            .values(
                status="running",
                claim_token=token,
                worker=worker_name(),
                attempts=Job.attempts + 1,
                started_at=now,
                heartbeat_at=now,
                progress=0.0,
                stage="starting",
            ),
        )
    return Claim(job_id, token) if taken == 1 else None


def report_progress(db: Database, c: Claim, fraction: float, stage: str) -> bool:
    """Store progress and heartbeat; returns whether cancellation was requested.

    Raises ClaimLost when the job is no longer this runner's to finish.
    """
    with db.transaction() as s:
        held = rows_updated(
            s,
            update(Job)
            .where(Job.id == c.job_id, Job.claim_token == c.token, Job.status == "running")
            .values(progress=min(max(fraction, 0.0), 1.0), stage=stage[:64], heartbeat_at=utcnow()),
        )
        if held != 1:
            raise ClaimLost(f"job {c.job_id} was taken over")
        return bool(s.scalar(select(Job.cancel_requested).where(Job.id == c.job_id)))


def heartbeat(db: Database, c: Claim) -> None:
    with db.transaction() as s:
        s.execute(
            update(Job)
            .where(Job.id == c.job_id, Job.claim_token == c.token, Job.status == "running")
            .values(heartbeat_at=utcnow())
        )


def settle_calibration(s: Session, job_ids: Any, job_status: JobStatus) -> None:
    """A calibration job that ended without a result hands its session back: cancelled ->
    draft (run it again), failed -> failed (fix the views, run again). Same transaction."""
    s.execute(
        update(CalibrationSession)
        .where(
            CalibrationSession.id.in_(
                select(Job.calibration_id).where(Job.id.in_(job_ids), Job.kind == "calibration")
            ),
            CalibrationSession.status.in_(("queued", "running")),
        )
        .values(status="draft" if job_status == "cancelled" else "failed")
    )


def end_claimed(db: Database, c: Claim, status: JobStatus, error: str, code: str) -> bool:
    """Mark the claimed job failed or cancelled; False if the claim was lost meanwhile."""
    with db.transaction() as s:
        done = rows_updated(
            s,
            update(Job)
            .where(Job.id == c.job_id, Job.claim_token == c.token, Job.status == "running")
            .values(**ended(status, error=error, error_code=code)),
        )
        if done == 1:
            settle_calibration(s, [c.job_id], status)
        return done == 1


def _runner_is_gone(worker: str | None, heartbeat_at: Any, lease: timedelta) -> bool:
    host, pid, started = [*(worker or "").split(":"), "", "", ""][:3]
    if host == socket.gethostname() and pid.isdigit():
        try:
            alive = _start_time(int(pid))
        except psutil.Error:  # this host hides its processes: the heartbeat decides
            pass
        else:
            if alive is None:
                return True
            try:  # "?" (unknown), or clock ticks written before start times were seconds
                recorded = float(started) if "." in started else None
            except ValueError:
                recorded = None
            return recorded is not None and abs(alive - recorded) > SAME_START_S
    return heartbeat_at is None or utcnow() - heartbeat_at > lease


def release_orphans(
    db: Database,
    *,
    lease_seconds: float,
    max_attempts: int,
    job_ids: Collection[int] | None = None,
) -> list[int]:
    """Running jobs whose runner died go back to queued, or fail after max_attempts.

    A runner is dead when its process on this host is gone (or its pid now belongs to another
    process), or, for runners on other hosts, when its heartbeat is older than the lease.
    Queued jobs whose cancellation raced with a release end cancelled. job_ids: only these
    jobs (default: all). Returns the ids put back in the queue.
    """
    lease = timedelta(seconds=lease_seconds)
    only: ColumnElement[bool] = true() if job_ids is None else Job.id.in_(job_ids)
    with db.session() as s:
        running = s.execute(
            select(
                Job.id,
                Job.claim_token,
                Job.worker,
                Job.heartbeat_at,
                Job.attempts,
                Job.cancel_requested,
            ).where(Job.status == "running", only)
        ).all()
    requeued: list[int] = []
    for job_id, token, worker, beat, attempts, cancel in running:
        if not _runner_is_gone(worker, beat, lease):
            continue
        if cancel:
            values = ended("cancelled", error="cancelled by request", error_code="cancelled")
        elif attempts >= max_attempts:
            values = ended(
                "failed",
                error_code="worker_lost",
                error=f"the worker running this job died {attempts} times; the job is not "
                "retried again (see the server log)",
            )
        else:
            values = {
                "status": "queued",
                "claim_token": None,
                "stage": "requeued after worker loss",
            }
        with db.transaction() as s:
            done = rows_updated(
                s,
                update(Job)
                .where(Job.id == job_id, Job.status == "running", Job.claim_token == token)
                .values(**values),
            )
            if done == 1 and values["status"] != "queued":
                settle_calibration(s, [job_id], values["status"])
        if done == 1 and values["status"] == "queued":
            requeued.append(job_id)
    with db.transaction() as s:
        stuck = list(
            s.scalars(
                select(Job.id).where(Job.status == "queued", Job.cancel_requested.is_(True), only)
            )
        )
        if stuck:
            s.execute(
                update(Job)
                .where(Job.id.in_(stuck), Job.status == "queued")
                .values(**ended("cancelled", error="cancelled by request", error_code="cancelled"))
            )
            settle_calibration(s, stuck, "cancelled")
    return requeued


def queued_job_ids(db: Database) -> list[int]:
    with db.session() as s:
        return list(s.scalars(select(Job.id).where(Job.status == "queued").order_by(Job.id)))
