"""The Celery backend against a real Redis and PostgreSQL: jobs submitted over HTTP run on a
separately started `cellgauge worker`, exactly once whatever the broker delivers."""

import os
import signal
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from subprocess import Popen

import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.db.models import Job
from app.main import create_app
from app.settings import Settings
from bench.workers import alive, children, forget_queue, start_worker, stop, wait_until_alive
from tests.conftest import (
    create_recipe,
    create_rig,
    eventually,
    make_settings,
    png,
    postgres_database,
    upload_job,
    wait_for,
)

pytestmark = pytest.mark.slow
REDIS = "redis://127.0.0.1:6379/0"
SLEEPY_LIMIT_S = 3.0  # soft time limit of test_sleepy jobs here; killed 1 s later


def broker() -> redis.Redis:
    r = redis.Redis.from_url(REDIS)
    try:
        r.ping()
    except redis.RedisError as exc:  # the machine provides Redis; say so plainly if it is down
        pytest.fail(f"Redis at 127.0.0.1:6379 is not reachable: {exc}")
    return r


def celery_settings(data_dir: Path, **overrides: object) -> Settings:
    values = {
        "broker_url": REDIS,
        "celery_queue": f"cg-test-{uuid.uuid4().hex[:8]}",
        # Short limits keep the visibility timeout short: a dead worker's message is back
        # within seconds. The pipeline's own limit is the one that applies.
        "time_limit_seconds": SLEEPY_LIMIT_S - 1.0,
        "pipeline_time_limits": {"test_sleepy": SLEEPY_LIMIT_S},
        "time_limit_grace_seconds": 1.0,
    }
    return make_settings(data_dir, **(values | overrides))


@dataclass
class Deployment:
    client: TestClient
    settings: Settings
    logs: Path
    workers: list[Popen[bytes]] = field(default_factory=list)

    def start_worker(self) -> Popen[bytes]:
        w = start_worker(self.settings, processes=2, log=self.logs / "worker.log")
        self.workers.append(w)
        wait_until_alive(w, lambda: self.readiness()["nodes"], self.logs / "worker.log")
        return w

    def readiness(self) -> dict:
        return self.client.get("/readyz").json()["checks"]["workers"]

    def job_row(self, job_id: int) -> Job:
        with self.client.app.state.ctx.db.session() as s:  # type: ignore[attr-defined]
            return s.scalars(select(Job).where(Job.id == job_id)).one()


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    """The API on PostgreSQL publishing to its own Redis queue, and one worker."""
    broker()  # fails plainly when Redis is down
    data_dir = tmp_path_factory.mktemp("cellgauge")
    for url in postgres_database():
        settings = celery_settings(data_dir, database_url=url)
        with TestClient(create_app(settings)) as client:
            d = Deployment(client, settings, data_dir)
            try:
                d.start_worker()
                yield d
            finally:
                for w in d.workers:
                    stop(w)
                forget_queue(REDIS, settings.celery_queue)


@pytest.fixture(scope="module")
def rig(deployment: Deployment) -> int:
    return create_rig(deployment.client, "cell-celery", calibrated=False)


def grey(level: int) -> bytes:
    return png(np.full((480, 640), level, np.uint8))


def sleepy(client: TestClient, name: str, **params: object) -> int:
    return create_recipe(client, name, pipeline="test_sleepy", params=params, features=[])


def test_http_jobs_run_on_the_separate_worker(deployment: Deployment, rig: int) -> None:
    client = deployment.client
    recipe = sleepy(client, "quick", seconds=0.2, steps=2)
    jobs = {upload_job(client, recipe, rig, grey(10 * i)).json()["id"]: 10.0 * i for i in range(4)}
    worker_pids = {p for w in deployment.workers for p in children(w.pid)}
    for job_id, level in jobs.items():
        job = wait_for(client, job_id, timeout=30)
        assert job["status"] == "succeeded", job
        assert [r["measured"] for r in job["results"]] == [pytest.approx(level)]
        runner_pid = int(str(deployment.job_row(job_id).worker).split(":")[1])
        assert runner_pid in worker_pids, "the job ran outside the worker's processes"
    ready = deployment.readiness()
    assert ready["ok"] is True and ready["backend"] == "celery"
    assert ready["workers_alive"] == 1 and ready["queue_depth"] == 0


def test_duplicate_messages_give_one_result_set(deployment: Deployment, rig: int) -> None:
    client = deployment.client
    job_id = upload_job(client, sleepy(client, "dup", seconds=0.3, steps=3), rig, grey(40)).json()[
        "id"
    ]
    dispatcher = client.app.state.supervisor.dispatcher  # type: ignore[attr-defined]
    for _ in range(3):  # both worker processes get a copy while the job is queued or running
        dispatcher.submit(job_id)
    job = wait_for(client, job_id, timeout=30)
    eventually(lambda: not dispatcher.in_flight(), 10, what="the duplicates consumed")
    again = client.get(f"/api/v1/jobs/{job_id}").json()
    assert again["status"] == "succeeded" and again["attempts"] == 1
    assert len(again["results"]) == 1 and again["finished_at"] == job["finished_at"]


def test_poison_job_fails_after_max_attempts(deployment: Deployment, rig: int) -> None:
    """A job that kills its worker process is redelivered (reject_on_worker_lost), taken over
    from its dead runner, and failed once it has killed max_attempts processes."""
    client = deployment.client
    recipe = sleepy(client, "poison", seconds=0.1, steps=1, crash=True)
    job = wait_for(client, upload_job(client, recipe, rig, grey(50)).json()["id"], timeout=60)
    assert job["status"] == "failed" and job["error_code"] == "worker_lost", job
    assert job["attempts"] == deployment.settings.max_attempts and job["results"] == []


def test_time_limit_fails_the_job(deployment: Deployment, rig: int) -> None:
    client = deployment.client
    recipe = sleepy(client, "endless", seconds=60, steps=600)
    started = time.monotonic()
    job = wait_for(client, upload_job(client, recipe, rig, grey(60)).json()["id"], timeout=30)
    took = time.monotonic() - started
    assert job["status"] == "failed" and job["error_code"] == "time_limit", job
    assert job["attempts"] == 1
    assert SLEEPY_LIMIT_S <= took < SLEEPY_LIMIT_S + 5.0  # the kill comes 1 s after the limit


def test_sigkill_of_the_worker_mid_job_then_another_worker(
    deployment: Deployment, rig: int
) -> None:
    client = deployment.client
    recipe = sleepy(client, "long", seconds=2.0, steps=20)
    job_id = upload_job(client, recipe, rig, grey(70)).json()["id"]
    wait_for(client, job_id, timeout=30, statuses={"running"})
    victim = deployment.workers[-1]
    processes = children(victim.pid)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    eventually(
        lambda: not [p for p in processes if alive(p)],
        10,
        what="the worker's processes ending with it",
    )
    assert client.get(f"/api/v1/jobs/{job_id}").json()["status"] in ("running", "queued")

    deployment.start_worker()
    job = wait_for(client, job_id, timeout=30)
    assert job["status"] == "succeeded" and job["attempts"] == 2
    assert [r["measured"] for r in job["results"]] == [pytest.approx(70.0)]
    # The dead worker's unacknowledged message comes back after the visibility timeout (it
    # may have been the one that ran the job); either way none is left and nothing ran twice.
    dispatcher = client.app.state.supervisor.dispatcher  # type: ignore[attr-defined]
    eventually(
        lambda: not dispatcher.in_flight(),
        deployment.settings.visibility_timeout_seconds + 10,
        0.2,
        "the dead worker's message redelivered",
    )
    again = client.get(f"/api/v1/jobs/{job_id}").json()
    assert again["finished_at"] == job["finished_at"] and len(again["results"]) == 1


def test_queue_depth_and_reoffer_without_workers(tmp_path: Path) -> None:
    """No worker: the job waits in the broker, once however many sweeps pass; a job whose
    message the broker lost is offered again."""
    r = broker()
    settings = celery_settings(tmp_path)
    try:
        with TestClient(create_app(settings)) as c:
            rig_id = create_rig(c, "idle", calibrated=False)
            job_id = upload_job(c, sleepy(c, "q", seconds=0.1), rig_id, grey(1)).json()["id"]
            time.sleep(4 * settings.sweep_seconds)
            ready = c.get("/readyz").json()["checks"]["workers"]
            assert ready["ok"] is True and ready["workers_alive"] == 0
            assert ready["queue_depth"] == 1 == r.llen(settings.celery_queue)
            r.delete(settings.celery_queue)
            eventually(lambda: r.llen(settings.celery_queue), 10, what="the job offered again")
            assert c.app.state.supervisor.dispatcher.in_flight() == {job_id}  # type: ignore[attr-defined]
            assert c.post(f"/api/v1/jobs/{job_id}/cancel").json()["status"] == "cancelled"
    finally:
        forget_queue(REDIS, settings.celery_queue)
