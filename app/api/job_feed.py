"""One database poll shared by every open job event stream.

Each open stream used to poll the database on its own (ten dashboards: ten polls every 0.3 s).
The feed polls once for all of them while at least one listens, and stops when the last one
leaves; each stream waits on it and sends what changed since the snapshot it saw last.
"""

import asyncio
import logging
import time
from collections import Counter
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, replace

from fastapi.concurrency import run_in_threadpool

from app.api.serializers import job_out
from app.context import Context
from app.db.models import FINAL
from app.services.job_events import JobState, state, watched_jobs

# A job that ended stays in the snapshot this long, so that a stream that missed a poll
# (or reconnected just then) still reports its final state.
RETAIN_S = 5.0
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JobSnapshot:
    state: JobState
    summary_json: str  # as in GET /jobs
    listed: bool = True  # queued, running or just ended: False for a job only a stream follows

    @property
    def final(self) -> bool:
        return self.state[0] in FINAL


class JobFeed:
    """The latest state of every queued or running job (and of jobs a stream follows),
    numbered by generation; one poll every ``interval_s`` while anyone listens."""

    def __init__(self, ctx: Context, interval_s: float = 0.3) -> None:
        self._ctx = ctx
        self.interval_s = interval_s
        self._jobs: dict[int, JobSnapshot] = {}
        self._generation = 0
        self._changed = asyncio.Condition()
        self._followed: Counter[int] = Counter()  # job ids single-job streams follow
        self._last_active: dict[int, float] = {}
        self._listeners = 0
        self._list_listeners = 0  # streams of all jobs (the others need only their job)
        self._task: asyncio.Task[None] | None = None

    @asynccontextmanager
    async def listening(self, job_id: int | None = None) -> AsyncIterator[int]:
        """While inside, the feed polls (and includes ``job_id`` whatever its status). Gives
        the generation to read ``after``: the current snapshot's predecessor where the feed
        was polling already, else the current one (its first poll is still to come)."""
        self._listeners += 1
        if job_id is None:
            self._list_listeners += 1
        else:
            self._followed[job_id] += 1
        start = self._generation - 1
        if self._task is None or self._task.done():
            self._jobs = {}  # what a dead task saw last is not news
            self._task = asyncio.create_task(self._run())
            start = self._generation
        try:
            yield start
        finally:
            self._listeners -= 1
            if job_id is None:
                self._list_listeners -= 1
            else:
                self._followed[job_id] -= 1
                if self._followed[job_id] <= 0:
                    del self._followed[job_id]
            if self._listeners == 0:
                await self.stop()

    async def after(self, generation: int) -> tuple[int, dict[int, JobSnapshot]]:
        """The first snapshot newer than ``generation`` (waits for it), with its number."""
        async with self._changed:
            await self._changed.wait_for(lambda: self._generation > generation)
            return self._generation, self._jobs

    async def stop(self) -> None:
        """Stop polling; what was seen is forgotten (a stream opened later must not be told
        of jobs as they were then)."""
        task, self._task = self._task, None
        self._jobs, self._last_active = {}, {}
        if task is None:
            return
        task.cancel()
        await asyncio.wait([task])  # not task itself: the caller's own cancellation stands
        if not task.cancelled() and task.exception() is not None:
            log.error("job feed: the poll loop had ended", exc_info=task.exception())

    async def _run(self) -> None:
        failing = 0  # polls failed in a row: the first is logged, then its end
        while True:
            now = time.monotonic()
            recent = {j for j, t in self._last_active.items() if now - t < RETAIN_S}
            try:
                jobs = await run_in_threadpool(self._poll, recent, set(self._followed))
            except Exception:  # the database away for a moment, a row that will not serialise
                if not failing:
                    log.warning(
                        "job feed: the poll failed; streams wait for the next", exc_info=True
                    )
                failing += 1
                await asyncio.sleep(self.interval_s)
                continue
            if failing:
                log.warning("job feed: polling again after %d failed polls", failing)
                failing = 0
            self._last_active = {j: t for j, t in self._last_active.items() if j in recent}
            self._last_active.update({j: now for j, snap in jobs.items() if not snap.final})
            async with self._changed:
                self._jobs, self._generation = jobs, self._generation + 1
                self._changed.notify_all()
            await asyncio.sleep(self.interval_s)

    def _poll(self, recent: set[int], followed: set[int]) -> dict[int, JobSnapshot]:
        """Queued and running jobs and those that just ended (while a stream of all jobs
        listens), and the jobs single-job streams follow."""
        listing = self._list_listeners > 0
        with self._ctx.db.session() as s:
            found = watched_jobs(s, ids=(recent if listing else set()) | followed, active=listing)
            snaps = {j.id: JobSnapshot(state(j), job_out(j).model_dump_json()) for j in found}
        return {j: replace(snap, listed=not snap.final or j in recent) for j, snap in snaps.items()}
