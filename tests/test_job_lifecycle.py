"""Cancel, worker crashes, pipeline errors and webhooks, with real worker processes."""

import json
import threading
import time
from datetime import timedelta
from http.server import BaseHTTPRequestHandler, HTTPServer

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.context import Context
from app.main import create_app
from app.worker.local_pool import LocalPoolDispatcher
from app.worker.supervisor import Supervisor
from tests.conftest import (
    create_recipe,
    create_rig,
    eventually,
    make_settings,
    png,
    upload_job,
    wait_for,
)

GREY = png(np.full((480, 640), 77, np.uint8))


@pytest.fixture(scope="module")
def rig(client: TestClient) -> int:
    return create_rig(client, "cell-lifecycle", calibrated=False)


def sleepy(client: TestClient, name: str, **params: object) -> int:
    return create_recipe(
        client,
        name,
        pipeline="test_sleepy",
        params=params,
        features=[{"name": "mean_grey", "nominal": 77, "lower_tol": -1, "upper_tol": 1}],
    )


def test_sleepy_job_succeeds_with_the_true_value(client: TestClient, rig: int) -> None:
    job = wait_for(
        client, upload_job(client, sleepy(client, "quick", seconds=0.1), rig, GREY).json()["id"]
    )
    assert job["status"] == "succeeded"
    assert job["results"][0]["measured"] == pytest.approx(77.0)
    assert job["verdict"] == "pass"


def test_cancel_running_job(client: TestClient, rig: int) -> None:
    job_id = upload_job(client, sleepy(client, "slow", seconds=30, steps=300), rig, GREY).json()[
        "id"
    ]
    running = wait_for(client, job_id, statuses={"running"})
    assert running["stage"].startswith("step") or running["stage"] in ("starting", "started")
    r = client.post(f"/api/v1/jobs/{job_id}/cancel")
    assert r.status_code == 200 and r.json()["cancel_requested"] is True
    job = wait_for(client, job_id, timeout=10)
    assert job["status"] == "cancelled" and job["results"] == []
    again = client.post(f"/api/v1/jobs/{job_id}/cancel")
    assert again.status_code == 409 and again.json()["code"] == "job_finished"


def test_cancel_queued_job(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """With no workers the job stays queued until cancelled; it never runs afterwards."""
    with TestClient(create_app(make_settings(tmp_path, workers=0))) as c:
        rig_id = create_rig(c, "idle", calibrated=False)
        job_id = upload_job(c, sleepy(c, "q", seconds=0.1), rig_id, GREY).json()["id"]
        assert c.get(f"/api/v1/jobs/{job_id}").json()["status"] == "queued"
        r = c.post(f"/api/v1/jobs/{job_id}/cancel")
        assert r.json()["status"] == "cancelled"
    with TestClient(create_app(make_settings(tmp_path, workers=1))) as c:
        job = wait_for(c, job_id, timeout=5)
        assert job["status"] == "cancelled" and job["attempts"] == 0


def test_pipeline_error_fails_the_job_and_the_worker_survives(client: TestClient, rig: int) -> None:
    bad = wait_for(
        client,
        upload_job(client, sleepy(client, "boom", seconds=0.05, fail=True), rig, GREY).json()["id"],
    )
    assert bad["status"] == "failed" and bad["error_code"] == "internal_error"
    assert "deliberate failure" in bad["error"] and bad["results"] == []
    ok = wait_for(
        client,
        upload_job(client, sleepy(client, "after-boom", seconds=0.05), rig, GREY).json()["id"],
    )
    assert ok["status"] == "succeeded"


def test_measurement_error_is_a_readable_reason(client: TestClient) -> None:
    rig_id = create_rig(client, "cell-blank")
    recipe = create_recipe(client, "hole-on-blank")
    job = wait_for(client, upload_job(client, recipe, rig_id, GREY, "blank.png").json()["id"])
    assert job["status"] == "failed" and job["error_code"] == "pattern_not_found"
    assert "no circular feature found" in job["error"]


def test_worker_crash_is_retried_then_failed(client: TestClient, rig: int) -> None:
    """A job that kills its worker every time ends failed after max_attempts, and its webhook
    still goes out (sent by the supervisor, not the dead worker); other jobs go on."""
    with HookServer() as hook:
        crash = upload_job(
            client,
            sleepy(client, "crash", seconds=0.05, crash=True),
            rig,
            GREY,
            webhook_url=hook.url,
        ).json()["id"]
        job = wait_for(client, crash, timeout=60)
        assert job["status"] == "failed" and job["error_code"] == "worker_lost"
        assert job["attempts"] == 3 and "died 3 times" in job["error"]
        assert wait_webhook(client, crash) == "HTTP 204"
        assert [b["status"] for b in hook.received] == ["failed"]
    ok = wait_for(
        client,
        upload_job(client, sleepy(client, "after-crash", seconds=0.05), rig, GREY).json()["id"],
    )
    assert ok["status"] == "succeeded"


def test_unstorable_result_fails_the_job_with_the_reason(client: TestClient, rig: int) -> None:
    job = wait_for(
        client,
        upload_job(client, sleepy(client, "nan", seconds=0.05, nan=True), rig, GREY).json()["id"],
    )
    assert job["status"] == "failed" and job["attempts"] == 1
    assert "no finite value for 'mean_grey'" in job["error"]


def test_workers_outlive_the_thread_that_started_them(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The kernel's parent-death signal follows the thread that forked a worker: a worker
    started from a short-lived thread must not die with it."""
    with TestClient(create_app(make_settings(tmp_path, workers=0))) as c:
        rig_id = create_rig(c, "threads", calibrated=False)
        job_id = upload_job(c, sleepy(c, "t", seconds=1.5), rig_id, GREY).json()["id"]
        settings = make_settings(tmp_path, workers=1)
        ctx = Context.create(settings)
        supervisor = Supervisor(ctx, lambda lost: LocalPoolDispatcher(settings, lost))
        starter = threading.Thread(target=supervisor.start)
        starter.start()
        starter.join()  # the thread that submitted the job is gone now
        try:
            job = wait_for(c, job_id, timeout=30)
        finally:
            supervisor.stop()
        assert job["status"] == "succeeded" and job["attempts"] == 1


class HookServer:
    """An MES stand-in on loopback that records webhook bodies; the first ``failures``
    calls answer 500."""

    def __init__(self, failures: int = 0) -> None:
        self.received: list[dict] = []
        outer = self

        class Hook(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                outer.received.append(
                    json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                )
                self.send_response(500 if len(outer.received) <= failures else 204)
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self._server = HTTPServer(("127.0.0.1", 0), Hook)
        self.url = f"http://127.0.0.1:{self._server.server_port}/mes/done"

    def __enter__(self) -> "HookServer":
        threading.Thread(target=self._server.serve_forever, daemon=True).start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.shutdown()


def wait_webhook(client: TestClient, job_id: int) -> str:
    def delivered() -> str | None:
        status = client.get(f"/api/v1/jobs/{job_id}").json()["webhook_status"]
        return None if status == "pending" else status

    return eventually(delivered, what=f"the webhook of job {job_id} leaving 'pending'")


def test_webhook_is_called_when_the_job_ends(client: TestClient, rig: int) -> None:
    with HookServer() as hook:
        job_id = upload_job(
            client,
            sleepy(client, "hooked", seconds=0.05),
            rig,
            GREY,
            part_serial="SN-HOOK",
            webhook_url=hook.url,
        ).json()["id"]
        wait_for(client, job_id)
        assert wait_webhook(client, job_id) == "HTTP 204"
        assert len(hook.received) == 1 and hook.received[0]["job_id"] == job_id
        assert hook.received[0]["verdict"] == "pass"
        assert hook.received[0]["part_serial"] == "SN-HOOK"


def test_webhook_is_retried_until_the_mes_answers(client: TestClient, rig: int) -> None:
    with HookServer(failures=2) as hook:
        job_id = upload_job(
            client, sleepy(client, "hook-retry", seconds=0.05), rig, GREY, webhook_url=hook.url
        ).json()["id"]
        wait_for(client, job_id)
        assert wait_webhook(client, job_id) == "HTTP 204"
        assert len(hook.received) == 3  # two 500s, then delivered; never again after that
        time.sleep(1.0)
        assert len(hook.received) == 3


def test_liveness_where_the_host_hides_its_processes(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A running job is released only when its runner is gone: its process (psutil, on every
    platform), or, where the host cannot say (access denied), a heartbeat older than the lease."""
    import psutil
    from sqlalchemy import update

    from app.db.models import Job, utcnow
    from app.services import job_lifecycle as lifecycle

    with TestClient(create_app(make_settings(tmp_path, workers=0))) as c:
        rig_id = create_rig(c, "hidden", calibrated=False)
        job_id = upload_job(c, sleepy(c, "h", seconds=0.1), rig_id, GREY).json()["id"]
        db = c.app.state.ctx.db  # type: ignore[attr-defined]
        claim = lifecycle.claim(db, job_id)  # this test's process is the job's runner
        assert claim is not None

        def release() -> list[int]:
            return lifecycle.release_orphans(db, lease_seconds=60, max_attempts=3)

        def set_job(**values: object) -> None:
            with db.transaction() as s:
                s.execute(update(Job).where(Job.id == job_id).values(**values))

        assert release() == []  # its process runs
        with db.session() as s:
            host, pid, started = str(s.get(Job, job_id).worker).split(":")  # type: ignore[union-attr]
        assert started != "?"

        def hidden(pid: int) -> psutil.Process:
            raise psutil.AccessDenied(pid)

        monkeypatch.setattr(lifecycle.psutil, "Process", hidden)
        assert release() == []  # the heartbeat is fresh
        set_job(heartbeat_at=utcnow() - timedelta(seconds=120))
        assert release() == [job_id]  # no word from it for longer than the lease
        monkeypatch.undo()

        # a pid now held by another process: the start time tells them apart
        assert lifecycle.claim(db, job_id) is not None
        set_job(worker=f"{host}:{pid}:{float(started) - 3600:.2f}", heartbeat_at=utcnow())
        assert release() == [job_id]
        # a clock step of a second moves psutil's start times: still the same process
        assert lifecycle.claim(db, job_id) is not None
        set_job(worker=f"{host}:{pid}:{float(started) + 1.0:.2f}")
        assert release() == []
