"""The Celery backend's app: broker settings, the one task, and the worker (`cellgauge worker`).

The task is run_job, the function the local pool runs. No result backend: a job's results
and state go only to the service's database, which stays the source of truth.

Delivery settings, from the integration notes: a message is acknowledged after the job
(acks_late), and put back when the worker process running it dies (reject_on_worker_lost);
each worker process reserves one message at a time (prefetch 1), so no job waits behind a
long one on a busy process; the Redis visibility timeout, after which an unacknowledged
message of a dead worker is delivered again, exceeds the longest possible job. A message
that arrives twice is harmless: run_job's database claim lets only one runner have the job.
"""

import os
import socket

from celery import Celery
from celery.exceptions import SoftTimeLimitExceeded
from celery.signals import worker_process_init

from app.settings import Settings

TASK = "cellgauge.run_job"
PING_TIMEOUT_S = 0.5


def make_celery(settings: Settings) -> Celery:
    if settings.broker_url is None:
        raise ValueError("the Celery backend needs CELLGAUGE_BROKER_URL")
    app = Celery("cellgauge", broker=settings.broker_url, set_as_current=False)
    vt = settings.visibility_timeout_seconds
    app.conf.update(
        task_default_queue=settings.celery_queue,
        # Workers of one queue answer pings on it only: "workers alive" is per deployment.
        control_exchange=settings.celery_queue,
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        task_serializer="json",
        accept_content=["json"],
        broker_transport_options={
            "visibility_timeout": vt,
            # Look for overdue messages every few seconds, not kombu's 10 x 10 s, so that
            # redelivery comes soon after the visibility timeout.
            "unacked_restore_interval": min(10.0, vt / 5),
            "unacked_restore_throttle": 1,
            "socket_connect_timeout": 2.0,
        },
        # A publish that fails is not fatal: the job is committed as queued and the
        # supervisor's sweep offers it again.
        task_publish_retry_policy={"max_retries": 1, "interval_start": 0.2},
        broker_connection_retry_on_startup=True,
        # On a lost broker connection let running jobs finish; their redelivered messages
        # find the jobs ended and are skipped.
        worker_cancel_long_running_tasks_on_connection_loss=False,
        worker_hijack_root_logger=False,
    )

    @app.task(name=TASK)
    def run_job_task(job_id: int) -> str:
        # Imported when run (run_worker loads it before the fork): publishers and pings
        # need not load the vision stack.
        from app.worker.runner import run_job

        return run_job(job_id, time_limit_errors=(SoftTimeLimitExceeded,))

    return app


def run_worker(settings: Settings) -> None:
    """A Celery worker with settings.workers prefork processes, until SIGTERM or SIGINT."""
    from app.context import import_pipeline_modules
    from app.worker.process import prepare_worker

    app = make_celery(settings)
    # Here, not only in each process: a worker that cannot load its pipelines fails at start
    # instead of failing every job it takes.
    import_pipeline_modules(settings)

    @worker_process_init.connect(weak=False)
    def _init(**_: object) -> None:
        prepare_worker(settings, os.getppid())

    app.worker_main(
        [
            "worker",
            "--loglevel=INFO",
            "--pool=prefork",
            f"--concurrency={settings.workers}",
            f"--queues={settings.celery_queue}",
            f"--hostname=cellgauge.{os.getpid()}@{socket.gethostname()}",
            # Neither is needed (no revokes to share, no events): both slow the start.
            "--without-mingle",
            "--without-gossip",
        ]
    )


def alive_nodes(app: Celery) -> list[str]:
    """Names of the workers that answer a broadcast ping within PING_TIMEOUT_S."""
    return sorted(name for reply in app.control.ping(timeout=PING_TIMEOUT_S) for name in reply)
