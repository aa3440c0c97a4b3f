"""What the job event stream reports: jobs whose status, progress or stage changed."""

from collections.abc import Iterable

from sqlalchemy import or_, select
from sqlalchemy.orm import Session, selectinload

from app.db.models import ACTIVE, Job, JobStatus

JobState = tuple[JobStatus, float, str]  # status, progress, stage


def watched_jobs(session: Session, *, ids: Iterable[int], active: bool) -> list[Job]:
    """The jobs ``ids``, and with ``active`` every queued and running job too."""
    q = select(Job).options(selectinload(Job.recipe)).order_by(Job.id)
    wanted = Job.id.in_(list(ids))
    return list(session.scalars(q.where(or_(Job.status.in_(ACTIVE), wanted) if active else wanted)))


def state(job: Job) -> JobState:
    """The fields whose change is an event."""
    return job.status, job.progress, job.stage
