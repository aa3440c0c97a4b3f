"""The scale-out backend, API side: offers jobs to `cellgauge worker` processes through Celery.

Each message names one job and carries the time limits of the job's pipeline. What is in
flight is read from the broker itself (the job ids of the messages waiting in the queue or
reserved by a worker), so the supervisor's sweep re-offers exactly the queued jobs that have
no message: one whose publish failed, or all of them after the broker lost its data. A job
released after its worker died is offered again at once by the supervisor: its old message
stays reserved by the dead worker until the visibility timeout. Duplicates from races are
skipped by run_job's claim.
"""

import json
import logging
import re
import time
import uuid

import redis
from kombu.utils.url import sanitize_url
from sqlalchemy import select

from app.context import Context
from app.db.models import Job, Recipe
from app.worker.celery_app import TASK, alive_nodes, make_celery

log = logging.getLogger(__name__)
UNACKED = "unacked"  # kombu's Redis hash of delivered, unacknowledged messages
_TASK_ID = re.compile(r"job-(\d+)-[0-9a-f]+")


def task_id(job_id: int) -> str:
    """A fresh message id that names its job: job-<id>-<random hex>."""
    return f"job-{job_id}-{uuid.uuid4().hex[:12]}"


def job_of(task: str) -> int | None:
    m = _TASK_ID.fullmatch(task)
    return int(m[1]) if m else None


class CeleryDispatcher:
    def __init__(self, ctx: Context) -> None:
        self._ctx = ctx
        self._settings = ctx.settings
        self._celery = make_celery(ctx.settings)
        self._redis = redis.Redis.from_url(
            str(ctx.settings.broker_url), socket_connect_timeout=2.0, socket_timeout=5.0
        )
        self._down_until = 0.0  # monotonic time

    def start(self) -> None:
        """Nothing to start: workers are separate processes, and a broker that is down now
        is tried again at each submission and sweep."""

    def _limits(self, job_id: int) -> tuple[float, float]:
        with self._ctx.db.session() as s:
            kind, pipeline = s.execute(
                select(Job.kind, Recipe.pipeline).outerjoin(Recipe).where(Job.id == job_id)
            ).one()
        soft = self._settings.time_limit_for("calibration" if kind == "calibration" else pipeline)
        return soft, soft + self._settings.time_limit_grace_seconds

    def submit(self, job_id: int) -> None:
        # While the broker is known to be down, skip at once (the next sweep offers the job
        # again) instead of making every request and sweep wait for connect timeouts.
        if time.monotonic() < self._down_until:
            return
        soft, hard = self._limits(job_id)
        try:
            self._celery.send_task(
                TASK,
                args=[job_id],
                task_id=task_id(job_id),
                soft_time_limit=soft,
                time_limit=hard,
            )
        except Exception as exc:  # kombu raises several kinds; the job is safe in the database
            log.warning("could not publish job %s (offered again later): %s", job_id, exc)
            self._down_until = time.monotonic() + self._settings.sweep_seconds / 2

    def in_flight(self) -> set[int]:
        """The jobs with a message waiting in the queue or reserved by a worker (reads every
        message: a sweep's cost grows with the queue, fine for the queues of a plant)."""
        queue = self._settings.celery_queue
        try:
            waiting = self._redis.lrange(queue, 0, -1)
            reserved = self._redis.hvals(UNACKED)
        except redis.RedisError:
            return set()
        headers = [json.loads(m)["headers"] for m in waiting]
        for raw in reserved:  # [message, exchange, routing key]: other queues' are not ours
            message, _, routing_key = json.loads(raw)
            if routing_key == queue:
                headers.append(message["headers"])
        ids = (job_of(h["id"]) for h in headers)
        return {i for i in ids if i is not None}

    def stop(self) -> None:
        self._celery.close()
        self._redis.close()

    def describe(self) -> dict[str, object]:
        """Queue depth: the broker's count of waiting messages. Workers alive: those that
        answer a broadcast ping within half a second. A worker's main process answers even
        while all its processes run long jobs, and a ping needs no tables or heartbeats of
        our own; the price is that this call waits out the timeout."""
        facts: dict[str, object] = {
            "backend": "celery",
            "broker": sanitize_url(str(self._settings.broker_url)),
            "queue": self._settings.celery_queue,
        }
        try:
            depth = self._redis.llen(self._settings.celery_queue)
        except redis.RedisError as exc:
            return facts | {"alive": False, "error": f"broker: {type(exc).__name__}: {exc}"}
        nodes = alive_nodes(self._celery)
        return facts | {
            "alive": True,
            "queue_depth": depth,
            "workers_alive": len(nodes),
            "nodes": nodes,
        }
