"""The embedded backend: a pool of worker processes inside `cellgauge serve`.

Facts this design rests on (see the integration notes): a dying worker breaks the whole
ProcessPoolExecutor, so the pool is rebuilt and the jobs it held are released; workers die
with the server (app.worker.process); the spawn start method avoids forking a threaded server.
"""

import functools
import logging
import multiprocessing
import os
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from app.settings import Settings
from app.worker.process import prepare_worker
from app.worker.runner import run_job

log = logging.getLogger(__name__)


def _worker_init(settings_json: str, parent_pid: int) -> None:
    prepare_worker(Settings.model_validate_json(settings_json), parent_pid)


class LocalPoolDispatcher:
    def __init__(self, settings: Settings, on_worker_lost: Callable[[], None]) -> None:
        """on_worker_lost is called from a pool thread after a worker died, to release and
        re-offer the jobs it held."""
        self._settings = settings
        self._on_worker_lost = on_worker_lost
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None
        self._futures: dict[int, Future[str] | None] = {}  # None: waiting for the submitter
        self._queue: queue.SimpleQueue[int | None] = queue.SimpleQueue()
        self._submitter = threading.Thread(
            target=self._submit_loop, name="pool-submitter", daemon=True
        )
        self._stopped = False

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self._settings.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(self._settings.model_dump_json(), os.getpid()),
        )

    def start(self) -> None:
        with self._lock:
            self._pool = self._new_pool()
        self._submitter.start()

    def submit(self, job_id: int) -> None:
        with self._lock:
            if self._stopped or job_id in self._futures:
                return
            self._futures[job_id] = None
        self._queue.put(job_id)

    def _submit_loop(self) -> None:
        # The pool starts worker processes inside submit(), in the calling thread, and the
        # kernel sends PR_SET_PDEATHSIG when that *thread* ends. Submitting from this one
        # long-lived thread keeps workers from being killed with a short-lived request thread.
        while (job_id := self._queue.get()) is not None:
            with self._lock:
                if self._stopped or self._pool is None:
                    return
                pool = self._pool
                try:
                    fut = pool.submit(run_job, job_id)
                except BrokenProcessPool:
                    pool = self._pool = self._new_pool()
                    fut = pool.submit(run_job, job_id)
                self._futures[job_id] = fut
            fut.add_done_callback(functools.partial(self._done, job_id, pool))

    def _done(self, job_id: int, pool: ProcessPoolExecutor, fut: Future[str]) -> None:
        with self._lock:
            self._futures.pop(job_id, None)
        exc = fut.exception() if not fut.cancelled() else None
        if isinstance(exc, BrokenProcessPool):
            log.error("a worker process died while job %s was in the pool", job_id)
            with self._lock:
                # Every future of a broken pool fails: rebuild once, for the first of them.
                if self._pool is pool and not self._stopped:
                    self._pool = self._new_pool()
                    pool.shutdown(wait=False, cancel_futures=True)
            self._on_worker_lost()
        elif exc is not None:
            log.error("job %s raised outside the runner: %r", job_id, exc)

    def in_flight(self) -> set[int]:
        with self._lock:
            return set(self._futures)

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            pool, self._pool = self._pool, None
        self._queue.put(None)
        if self._submitter.is_alive():
            self._submitter.join(timeout=5)
        if pool is not None:
            # Jobs not started yet stay queued in the database for the next start.
            pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> dict[str, object]:
        """workers_alive is the pool's size while it runs: it starts its processes on demand
        and replaces a dead one with a new pool."""
        with self._lock:
            alive = self._pool is not None and not self._stopped
            return {
                "backend": "local",
                "workers": self._settings.workers,
                "workers_alive": self._settings.workers if alive else 0,
                "alive": alive,
                "in_flight": len(self._futures),
            }
