"""The scale-out deployment's configuration, without running it: Celery delivery settings,
time limits, the compose file (no Docker engine here) and an embedded service free of Celery."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from app.cli import build_parser, db_upgrade, ping, serve, worker
from app.settings import Settings
from app.worker.celery_app import make_celery
from app.worker.celery_dispatch import job_of, task_id

ROOT = Path(__file__).resolve().parents[1]


def test_time_limits_per_pipeline_and_a_visibility_timeout_beyond_the_longest_job() -> None:
    s = Settings(
        time_limit_seconds=600,
        pipeline_time_limits={"calibration": 3600, "planar_gauge": 120},
        time_limit_grace_seconds=30,
    )
    assert s.time_limit_for("planar_gauge") == 120
    assert s.time_limit_for("calibration") == 3600
    assert s.time_limit_for("circle_gauge") == 600
    hard = 3600 + 30  # the calibration job's kill time
    assert s.visibility_timeout_seconds == 3660 > hard


def test_celery_acks_late_redelivers_and_keeps_no_results() -> None:
    s = Settings(broker_url="redis://127.0.0.1:6379/3", celery_queue="plant-7")
    conf = make_celery(s).conf
    assert conf.task_acks_late is True and conf.task_reject_on_worker_lost is True
    assert conf.worker_prefetch_multiplier == 1
    assert conf.task_ignore_result is True and conf.result_backend is None
    assert conf.task_default_queue == "plant-7" == conf.control_exchange
    options = conf.broker_transport_options
    assert options["visibility_timeout"] == s.visibility_timeout_seconds
    assert options["unacked_restore_interval"] == 10.0


def test_celery_needs_a_broker() -> None:
    with pytest.raises(ValueError, match="CELLGAUGE_BROKER_URL"):
        make_celery(Settings())
    args = build_parser().parse_args(["worker"])
    with pytest.raises(SystemExit, match="CELLGAUGE_BROKER_URL"):
        args.func(args)


def test_message_ids_name_their_job() -> None:
    a, b = task_id(42), task_id(42)
    assert a != b and job_of(a) == 42 == job_of(b)
    assert job_of("4f0c2a9e-0d5b-4b7e-a1c2-9e1b0f3d2c11") is None  # not one of ours
    assert job_of("job-x-abc") is None


def test_settings_travel_to_a_child_process_through_the_environment() -> None:
    s = Settings(data_dir=Path("/srv/d"), workers=3, pipeline_time_limits={"x": 5.0})
    env = s.as_environ()
    assert env == {
        "CELLGAUGE_DATA_DIR": "/srv/d",
        "CELLGAUGE_WORKERS": "3",
        "CELLGAUGE_PIPELINE_TIME_LIMITS": '{"x": 5.0}',
    }
    out = subprocess.run(
        [sys.executable, "-c", "from app.settings import Settings; print(Settings().model_dump())"],
        env={k: v for k, v in os.environ.items() if not k.startswith("CELLGAUGE_")} | env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "'workers': 3" in out and "'pipeline_time_limits': {'x': 5.0}" in out


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_runs_each_service_with_a_real_command(compose: dict) -> None:
    services = compose["services"]
    assert set(services) == {"api", "worker", "redis", "postgres", "migrate"}
    expected = {"api": serve, "worker": worker, "migrate": db_upgrade}
    for name, func in expected.items():
        command = services[name]["command"]
        assert command[0] == "cellgauge"
        assert build_parser().parse_args(command[1:]).func is func, name
    health = services["worker"]["healthcheck"]["test"]
    assert health[0] == "CMD" and health[1] == "cellgauge"
    assert build_parser().parse_args(health[2:]).func is ping
    assert "/readyz" in " ".join(services["api"]["healthcheck"]["test"])


def test_compose_wiring(compose: dict) -> None:
    services = compose["services"]
    for name in ("redis", "postgres", "api", "worker"):
        assert services[name]["healthcheck"]["test"], name
    for name in ("api", "worker", "migrate"):
        env = services[name]["environment"]
        assert env["CELLGAUGE_DATABASE_URL"].startswith("postgresql+psycopg://")
        assert "@postgres:5432/" in env["CELLGAUGE_DATABASE_URL"]
        assert env["CELLGAUGE_BROKER_URL"] == "redis://redis:6379/0"
        # Every process reaches the same blobs: the data directory is one shared volume.
        assert f"cellgauge-data:{env['CELLGAUGE_DATA_DIR']}" in services[name]["volumes"]
    for name in ("api", "worker"):
        needs = services[name]["depends_on"]
        assert needs["migrate"]["condition"] == "service_completed_successfully"
        assert needs["redis"]["condition"] == "service_healthy"
    assert services["migrate"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["migrate"]["restart"] == "no"
    # --scale worker=N: nothing in the worker may be unique to one container.
    assert not {"ports", "container_name"} & set(services["worker"])
    named = {v.split(":")[0] for s in services.values() for v in s.get("volumes", [])}
    assert named == set(compose["volumes"]) == {"cellgauge-data", "postgres-data", "redis-data"}


def test_the_embedded_service_runs_without_celery_or_redis(tmp_path: Path) -> None:
    """Import the app and the CLI with Celery, kombu and redis made unimportable, and serve
    a request from the embedded app with a local pool."""
    code = f"""
import sys
for name in ("celery", "kombu", "redis", "billiard"):
    sys.modules[name] = None
from fastapi.testclient import TestClient
import app.cli
from app.main import create_app
from app.settings import Settings
with TestClient(create_app(Settings(data_dir={str(tmp_path)!r}, workers=1))) as c:
    print(c.get("/readyz").json()["checks"]["workers"]["backend"])
"""
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "local"
