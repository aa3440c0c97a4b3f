"""Server-sent events for live job progress (the dashboard falls back to polling)."""

import asyncio
import time
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from app.api.deps import CtxDep
from app.api.serializers import job_out
from app.context import Context
from app.errors import NotFound
from app.services.job_events import FINAL, state, watched_jobs

router = APIRouter(prefix="/jobs", tags=["jobs"])
POLL_S = 0.3
KEEPALIVE_S = 10.0
# A stream ends after this long and the browser's EventSource reconnects: a server shutdown
# waits for open responses, so none may stay open for ever.
STREAM_S = 20.0


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}, "description": "An event stream"}},
)
async def job_events(
    ctx: CtxDep,
    job_id: Annotated[int | None, Query(description="Follow this job only")] = None,
) -> StreamingResponse:
    """Server-sent events. Each `job` event's data is a job summary (as in ``GET /jobs``),
    sent when the job's status, progress or stage changed (first: the current state).

    Without ``job_id``: every queued or running job, and each once more when it ends. With
    ``job_id``: that job; after its final state an `end` event closes the stream. Streams
    close after about 20 s; EventSource reconnects by itself (``retry`` is 1 s).
    """
    if job_id is not None:
        await run_in_threadpool(_require, ctx, job_id)
    return StreamingResponse(
        _stream(ctx, job_id),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )


def _require(ctx: Context, job_id: int) -> None:
    with ctx.db.session() as s:
        if not watched_jobs(s, job_id=job_id, also=()):
            raise NotFound(f"job {job_id} does not exist", "job_not_found")


def _poll(ctx: Context, job_id: int | None, also: set[int]) -> list[tuple[int, tuple, str]]:
    with ctx.db.session() as s:
        return [
            (j.id, state(j), job_out(j).model_dump_json())
            for j in watched_jobs(s, job_id=job_id, also=also)
        ]


async def _stream(ctx: Context, job_id: int | None) -> AsyncIterator[str]:
    yield "retry: 1000\n\n"
    seen: dict[int, tuple] = {}
    active: set[int] = set()
    start = last_sent = time.monotonic()
    while time.monotonic() - start < STREAM_S:
        for jid, st, body in await run_in_threadpool(_poll, ctx, job_id, active):
            if seen.get(jid) != st:
                seen[jid] = st
                last_sent = time.monotonic()
                yield f"event: job\ndata: {body}\n\n"
            (active.discard if st[0] in FINAL else active.add)(jid)
            if job_id is not None and st[0] in FINAL:
                yield "event: end\ndata: {}\n\n"
                return
        if time.monotonic() - last_sent > KEEPALIVE_S:
            last_sent = time.monotonic()
            yield ": keep-alive\n\n"
        await asyncio.sleep(POLL_S)
