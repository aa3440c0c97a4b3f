"""The MES callback: POST the job summary to the job's webhook URL when it ends."""

import logging
import time

import httpx
from sqlalchemy import update

from app.context import Context
from app.db.models import Job
from app.services.jobs import get_job, job_summary

log = logging.getLogger(__name__)
RETRY_DELAYS = (0.0, 1.0, 3.0)


def send_job_webhook(ctx: Context, job_id: int) -> None:
    """Best effort, three tries; the outcome is stored in jobs.webhook_status."""
    with ctx.db.session() as s:
        job = get_job(s, job_id)
        url, body = job.webhook_url, job_summary(job)
    if not url:
        return
    status = "not sent"
    for delay in RETRY_DELAYS:
        time.sleep(delay)
        try:
            r = httpx.post(url, json=body, timeout=ctx.settings.webhook_timeout_seconds)
            status = f"HTTP {r.status_code}"
            if r.is_success:
                break
        except httpx.HTTPError as exc:
            status = f"error: {type(exc).__name__}: {exc}"[:200]
    else:
        log.warning("webhook for job %s failed: %s", job_id, status)
    with ctx.db.transaction() as s:
        s.execute(update(Job).where(Job.id == job_id).values(webhook_status=status[:200]))
