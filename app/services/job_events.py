"""What the job event stream reports: jobs whose status, progress or stage changed."""

from collections.abc import Iterable

from sqlalchemy import or_, select
from sqlalchemy.orm import Session, selectinload

from app.db.models import ACTIVE, Job, JobStatus

JobState = tuple[JobStatus, float, str]  # status, progress, stage


def watched_jobs(session: Session, *, job_id: int | None, also: Iterable[int]) -> list[Job]:
    """The one job asked for; or every queued and running job plus ``also`` (jobs seen
    active before, so that their final state is reported once)."""
    q = select(Job).options(selectinload(Job.recipe)).order_by(Job.id)
    if job_id is not None:
        q = q.where(Job.id == job_id)
    else:
        q = q.where(or_(Job.status.in_(ACTIVE), Job.id.in_(list(also))))
    return list(session.scalars(q))


def state(job: Job) -> JobState:
    """The fields whose change is an event."""
    return job.status, job.progress, job.stage
