"""Server-sent events for live job progress (the dashboard falls back to polling)."""

import asyncio
import time
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.sse import EventSourceResponse, ServerSentEvent

from app.api.deps import CtxDep
from app.api.job_feed import JobFeed, JobSnapshot
from app.context import Context
from app.db.models import Job
from app.errors import NotFound

router = APIRouter(prefix="/jobs", tags=["jobs"])
# A stream ends after this long and the browser's EventSource reconnects: a server shutdown
# waits for open responses, so none may stay open for ever.
STREAM_S = 20.0


def get_feed(request: Request) -> JobFeed:
    return request.app.state.job_feed


async def followed_job(
    ctx: CtxDep,
    job_id: Annotated[int | None, Query(description="Follow this job only")] = None,
) -> int | None:
    """The job to follow, checked before the stream starts (an unknown one is a 404)."""
    if job_id is not None:
        await run_in_threadpool(_require, ctx, job_id)
    return job_id


def _require(ctx: Context, job_id: int) -> None:
    with ctx.db.session() as s:
        if s.get(Job, job_id) is None:
            raise NotFound(f"job {job_id} does not exist", "job_not_found")


@router.get("/events", response_class=EventSourceResponse)
async def job_events(
    feed: Annotated[JobFeed, Depends(get_feed)],
    job_id: Annotated[int | None, Depends(followed_job)],
) -> AsyncIterator[ServerSentEvent]:
    """Server-sent events. Each `job` event's data is a job summary (as in ``GET /jobs``),
    sent when the job's status, progress or stage changed (first: the current state).

    Without ``job_id``: every queued or running job, and each once more when it ends (a
    stream opened within a few seconds of the end gets that final state too). With
    ``job_id``: that job; after its final state an `end` event closes the stream. Streams
    close after about 20 s; EventSource reconnects by itself (``retry`` is 1 s).
    """
    yield ServerSentEvent(retry=1000)
    seen: dict[int, JobSnapshot] = {}
    deadline = time.monotonic() + STREAM_S
    async with feed.listening(job_id) as generation:
        while (left := deadline - time.monotonic()) > 0:
            try:
                generation, jobs = await asyncio.wait_for(feed.after(generation), left)
            except TimeoutError:
                return
            if job_id is not None:
                jobs = {job_id: jobs[job_id]} if job_id in jobs else {}
            else:  # not the ended jobs that are there only because another stream follows them
                jobs = {j: snap for j, snap in jobs.items() if snap.listed}
            for jid, snap in jobs.items():
                if seen.get(jid) is None or seen[jid].state != snap.state:
                    seen[jid] = snap
                    yield ServerSentEvent(event="job", raw_data=snap.summary_json)
                if job_id is not None and snap.final:
                    yield ServerSentEvent(event="end", data={})
                    return
