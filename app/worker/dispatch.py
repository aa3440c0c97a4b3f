"""Dispatch backends carry job ids to workers; the database stays the source of truth.

A backend must tolerate an id offered twice or for a job no longer queued (run_job skips
it), so the supervisor can simply re-offer every queued job now and then. Backends: the
local pool (app.worker.local_pool) and Celery (app.worker.celery_dispatch).
"""

from typing import Protocol


class Dispatcher(Protocol):
    def start(self) -> None:
        """Start workers (or connect to the broker)."""

    def submit(self, job_id: int) -> None:
        """Offer a committed, queued job to a worker."""

    def in_flight(self) -> set[int]:
        """Ids handed out and not yet finished, as far as this process knows."""

    def stop(self) -> None:
        """Stop taking work; let running jobs end or be recovered later."""

    def describe(self) -> dict[str, object]:
        """Operational facts for /readyz: backend name, alive (can take jobs now),
        workers_alive, and queue_depth where the backend has a queue of its own."""
