"""The MES callback: POST the job summary to the job's webhook URL once it has ended.

An outbox on the job row: a final transition sets webhook_status = 'pending'. A delivery
first claims the attempt in the database (so two processes never post the same attempt),
then posts; failures are retried with doubling delays until webhook_max_attempts. A process
that dies mid-delivery leaves the job pending; it is retried when its claim times out.
"""

import logging
from datetime import timedelta

import httpx
from sqlalchemy import or_, select, update

from app.context import Context
from app.db.engine import rows_updated
from app.db.models import Job, utcnow
from app.services.jobs import get_job, job_summary

log = logging.getLogger(__name__)
CLAIM_SECONDS = 60.0


def due_webhooks(ctx: Context) -> list[int]:
    with ctx.db.session() as s:
        return list(
            s.scalars(
                select(Job.id).where(
                    Job.webhook_status == "pending",
                    or_(Job.webhook_next_at.is_(None), Job.webhook_next_at <= utcnow()),
                )
            )
        )


def deliver_webhook(ctx: Context, job_id: int) -> None:
    """One delivery attempt, if one is due for this job."""
    now = utcnow()
    with ctx.db.transaction() as s:
        claimed = rows_updated(
            s,
            update(Job)
            .where(
                Job.id == job_id,
                Job.webhook_status == "pending",
                or_(Job.webhook_next_at.is_(None), Job.webhook_next_at <= now),
            )
            .values(
                webhook_attempts=Job.webhook_attempts + 1,
                webhook_next_at=now + timedelta(seconds=CLAIM_SECONDS),
            ),
        )
        if claimed != 1:
            return
        job = get_job(s, job_id)
        url, body, attempts = job.webhook_url, job_summary(job), job.webhook_attempts
    try:
        r = httpx.post(str(url), json=body, timeout=ctx.settings.webhook_timeout_seconds)
        outcome, ok = f"HTTP {r.status_code}", r.is_success
    except httpx.HTTPError as exc:
        outcome, ok = f"{type(exc).__name__}: {exc}", False
    settings = ctx.settings
    values: dict[str, object]
    if ok:
        values = {"webhook_status": outcome[:200], "webhook_next_at": None}
    elif attempts >= settings.webhook_max_attempts:
        log.warning("webhook for job %s given up after %d attempts: %s", job_id, attempts, outcome)
        values = {"webhook_status": f"failed: {outcome}"[:200], "webhook_next_at": None}
    else:
        delay = settings.webhook_retry_seconds * 2 ** (attempts - 1)
        values = {"webhook_next_at": utcnow() + timedelta(seconds=delay)}
    with ctx.db.transaction() as s:
        s.execute(update(Job).where(Job.id == job_id).values(**values))
