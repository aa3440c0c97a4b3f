"""kill -9 of `cellgauge serve` mid-job loses no job and runs none twice."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from bench.workers import alive, children
from tests.conftest import FINAL, TEST_PIPELINES, eventually, png

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


LISTENING = re.compile(rb"Uvicorn running on http://127\.0\.0\.1:(\d+)")


def start_server(data_dir: Path) -> tuple[subprocess.Popen[bytes], str]:
    """The server on a port the system picks (no other test can take it first) and its API's
    base URL, read from the server's log once it is ready."""
    log = data_dir / "server.log"
    seen = log.stat().st_size if log.exists() else 0
    env = os.environ | {
        "CELLGAUGE_PIPELINE_MODULES": json.dumps(TEST_PIPELINES),
        "CELLGAUGE_SWEEP_SECONDS": "0.5",
        "CELLGAUGE_HEARTBEAT_SECONDS": "0.5",
        "PYTHONPATH": str(ROOT),
    }
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.cli",
            "--data-dir",
            str(data_dir),
            "serve",
            "--port",
            "0",
            "--workers",
            "2",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=log.open("ab"),
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if (found := LISTENING.search(log.read_bytes()[seen:])) is not None:
            url = f"http://127.0.0.1:{int(found.group(1))}"
            try:
                if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                    return proc, f"{url}/api/v1"
            except httpx.HTTPError:
                pass
        if proc.poll() is not None:
            raise AssertionError(log.read_text())
        time.sleep(0.2)
    raise AssertionError("server did not become ready")


def test_kill_9_mid_job_then_restart(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    server, base = start_server(data)
    try:
        rig = httpx.post(
            f"{base}/rigs",
            json={"name": "r", "cameras": [{"role": "c1", "width": 64, "height": 48}]},
        ).json()["id"]
        recipe = httpx.post(
            f"{base}/recipes",
            json={
                "name": "sleepy",
                "pipeline": "test_sleepy",
                "params": {"seconds": 1.5},
                "features": [
                    {"name": "mean_grey", "nominal": 0, "lower_tol": -1000, "upper_tol": 1000}
                ],
            },
        ).json()["id"]
        jobs = {}
        for i in range(6):
            image = png(np.full((48, 64), 10 * i, np.uint8))
            r = httpx.post(
                f"{base}/jobs/upload",
                data={"recipe_id": recipe, "rig_id": rig},
                files=[("images", (f"{i}.png", image))],
            )
            assert r.status_code == 201, r.text
            jobs[r.json()["id"]] = 10.0 * i

        def states() -> list[str]:
            return [httpx.get(f"{base}/jobs/{j}").json()["status"] for j in jobs]

        eventually(
            lambda: {"running", "queued"} <= set(states()), 30, 0.1, "one job running, one queued"
        )
        workers = children(server.pid)
        assert workers, "no worker processes found"
        os.kill(server.pid, signal.SIGKILL)
        server.wait()
        eventually(
            lambda: not [p for p in workers if alive(p)],
            10,
            what="the pool workers ending with the killed server",
        )

        server, base = start_server(data)

        def ended() -> list[dict]:
            done = [httpx.get(f"{base}/jobs/{j}").json() for j in jobs]
            return done if all(d["status"] in FINAL for d in done) else []

        done = eventually(ended, 60, 0.2, "every job ending after the restart")
        for d in done:
            assert d["status"] == "succeeded", d
            assert len(d["results"]) == 1, "a job stored its results twice"
            assert d["results"][0]["measured"] == pytest.approx(jobs[d["id"]])
            assert 1 <= d["attempts"] <= 2
        assert any(d["attempts"] == 2 for d in done), "no job was interrupted by the kill"
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
