"""Job state transitions that runners and supervisors make, each one guarded in the database.

A runner claims a queued job (status and claim token change in one UPDATE ... WHERE
status = 'queued'), so two runners never both take it; results are written only together
with the final status and only while the claim token is still the runner's.
"""

import os
import socket
import uuid
from dataclasses import dataclass
from datetime import timedelta

from sqlalchemy import select, update

from app.db.engine import Database
from app.db.models import Job, utcnow


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass(frozen=True)
class Claim:
    job_id: int
    token: str


def claim(db: Database, job_id: int) -> Claim | None:
    token = uuid.uuid4().hex
    now = utcnow()
    with db.transaction() as s:
        taken = s.execute(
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
            )
        ).rowcount
    return Claim(job_id, token) if taken == 1 else None


def report_progress(db: Database, c: Claim, fraction: float, stage: str) -> bool:
    """Store progress and heartbeat; returns whether cancellation was requested."""
    with db.transaction() as s:
        s.execute(
            update(Job)
            .where(Job.id == c.job_id, Job.claim_token == c.token)
            .values(progress=min(max(fraction, 0.0), 1.0), stage=stage[:64], heartbeat_at=utcnow())
        )
        return bool(s.scalar(select(Job.cancel_requested).where(Job.id == c.job_id)))


def heartbeat(db: Database, c: Claim) -> None:
    with db.transaction() as s:
        s.execute(
            update(Job)
            .where(Job.id == c.job_id, Job.claim_token == c.token, Job.status == "running")
            .values(heartbeat_at=utcnow())
        )


def end_unclaimed(db: Database, c: Claim, status: str, error: str, code: str) -> bool:
    """Mark the claimed job failed or cancelled; False if the claim was lost meanwhile."""
    with db.transaction() as s:
        return (
            s.execute(
                update(Job)
                .where(Job.id == c.job_id, Job.claim_token == c.token, Job.status == "running")
                .values(status=status, error=error, error_code=code, finished_at=utcnow())
            ).rowcount
            == 1
        )


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _runner_is_gone(job: Job, lease: timedelta) -> bool:
    host, _, pid = (job.worker or ":").rpartition(":")
    if host == socket.gethostname() and pid.isdigit() and not _pid_alive(int(pid)):
        return True
    return job.heartbeat_at is None or utcnow() - job.heartbeat_at > lease


def release_orphans(db: Database, *, lease_seconds: float, max_attempts: int) -> list[int]:
    """Running jobs whose runner died go back to queued, or fail after max_attempts.

    A runner is dead when its process on this host is gone, or its heartbeat is older than the
    lease (runners on other hosts). Returns the ids put back in the queue.
    """
    lease = timedelta(seconds=lease_seconds)
    requeued: list[int] = []
    with db.transaction() as s:
        for job in s.scalars(select(Job).where(Job.status == "running")):
            if not _runner_is_gone(job, lease):
                continue
            if job.attempts >= max_attempts:
                job.status = "failed"
                job.error_code = "worker_lost"
                job.error = (
                    f"the worker running this job died {job.attempts} times; "
                    "the job is not retried again (see the server log)"
                )
                job.finished_at = utcnow()
            elif job.cancel_requested:
                job.status = "cancelled"
                job.error = "cancelled by request"
                job.finished_at = utcnow()
            else:
                job.status = "queued"
                job.claim_token = None
                job.stage = "requeued after worker loss"
                requeued.append(job.id)
    return requeued


def queued_job_ids(db: Database) -> list[int]:
    with db.session() as s:
        return list(s.scalars(select(Job.id).where(Job.status == "queued").order_by(Job.id)))
