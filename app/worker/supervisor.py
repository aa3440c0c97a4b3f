"""Keeps the queue moving: releases jobs of dead runners and re-offers queued jobs.

Runs in `cellgauge serve` and `cellgauge worker`: once at start (crash recovery), after a
worker died, and every sweep_seconds (jobs committed by another process, lost submissions,
webhooks due for a retry).
"""

import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from app.context import Context
from app.services import job_lifecycle as lifecycle
from app.worker.dispatch import Dispatcher
from app.worker.webhooks import deliver_webhook, due_webhooks

log = logging.getLogger(__name__)
DispatcherFactory = Callable[[Callable[[], None]], Dispatcher]
"""Builds a dispatcher given the hook it calls when a worker was lost."""


class Supervisor:
    def __init__(self, ctx: Context, make_dispatcher: DispatcherFactory) -> None:
        self._ctx = ctx
        self._sweep_lock = threading.Lock()
        self._stop = threading.Event()
        self.dispatcher = make_dispatcher(self.sweep)
        self._thread = threading.Thread(target=self._loop, name="job-sweeper", daemon=True)
        self._webhooks = ThreadPoolExecutor(max_workers=2, thread_name_prefix="webhook")

    def start(self) -> None:
        self.dispatcher.start()
        self.sweep()
        self._thread.start()

    def sweep(self) -> None:
        s = self._ctx.settings
        with self._sweep_lock:
            try:
                released = lifecycle.release_orphans(
                    self._ctx.db, lease_seconds=s.lease_seconds, max_attempts=s.max_attempts
                )
                if released:
                    log.warning("re-queued jobs %s after their worker was lost", released)
                for job_id in released:  # at once: a broker may still hold the old message
                    self.dispatcher.submit(job_id)
                # Queued first, in flight second: a job taken in between counts as busy.
                queued = lifecycle.queued_job_ids(self._ctx.db)
                busy = self.dispatcher.in_flight()
                for job_id in queued:
                    if job_id not in busy:
                        self.dispatcher.submit(job_id)
                for job_id in due_webhooks(self._ctx):
                    self._webhooks.submit(deliver_webhook, self._ctx, job_id)
            except Exception:
                log.exception("sweep failed; retrying in %.0f s", s.sweep_seconds)

    def _loop(self) -> None:
        while not self._stop.wait(self._ctx.settings.sweep_seconds):
            self.sweep()

    def stop(self) -> None:
        self._stop.set()
        self.dispatcher.stop()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._webhooks.shutdown(wait=False, cancel_futures=True)
