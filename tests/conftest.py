"""Shared fixtures: a real app (SQLite file in a temp dir, real worker processes) and data."""

import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

import cv2
import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from app.main import create_app
from app.services.calibration_codec import from_measurement
from app.settings import Settings
from measurement.camera import Calibration
from measurement.synthetic.plane_disk import PlaneDiskScene, demo_scene, render_plane_disk

POSTGRES_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"


def postgres_database() -> Iterator[str]:
    name = f"cg_test_{uuid.uuid4().hex[:8]}"
    admin = create_engine(POSTGRES_ADMIN, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as c:
            c.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:  # the machine provides PostgreSQL; say so plainly if it is down
        pytest.fail(f"PostgreSQL at 127.0.0.1:5432 is not reachable: {exc}")
    try:
        yield str(make_url(POSTGRES_ADMIN).set(database=name))
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
        admin.dispose()


TEST_PIPELINES = ["tests.support.pipelines"]
FINAL = {"succeeded", "failed", "cancelled"}


def make_settings(data_dir: Path, **overrides: object) -> Settings:
    values: dict[str, object] = {
        "data_dir": data_dir,
        "workers": 2,
        "sweep_seconds": 0.5,
        "heartbeat_seconds": 0.5,
        "pipeline_modules": TEST_PIPELINES,
        "webhook_retry_seconds": 0.2,
    }
    return Settings(**(values | overrides))


def app_client(database: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """The app with its worker pool on "sqlite" or "postgresql" (a fresh database)."""
    data_dir = tmp_path_factory.mktemp("cellgauge")
    if database == "sqlite":
        with TestClient(create_app(make_settings(data_dir))) as c:
            yield c
        return
    for url in postgres_database():
        with TestClient(create_app(make_settings(data_dir, database_url=url))) as c:
            yield c


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def client(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[TestClient]:
    """The app on each database, one per test module (spawning workers costs a second). A
    module whose checks do not depend on the database overrides it with ``sqlite_only``."""
    yield from app_client(request.param, tmp_path_factory)


def sqlite_only(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    yield from app_client("sqlite", tmp_path_factory)


def png(pixels: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", pixels)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


def disk_scene(diameter_mm: float, centre_mm: tuple[float, float]) -> PlaneDiskScene:
    return demo_scene(centre_mm=centre_mm, radius_mm=diameter_mm / 2)


def disk_png(
    diameter_mm: float, centre_mm: tuple[float, float] = (0.0, 0.0), seed: int = 0
) -> bytes:
    return png(render_plane_disk(disk_scene(diameter_mm, centre_mm), np.random.default_rng(seed)))


def calibration_body(rig_id: int, activate: bool = True) -> dict[str, object]:
    """The renderer's own camera and plane, as an imported calibration."""
    scene = demo_scene()
    return {
        "rig_id": rig_id,
        "name": "renderer truth",
        "mode": "reference_plane",
        "result": from_measurement(Calibration({"c1": scene.camera}, {"c1": scene.plane})),
        "activate": activate,
    }


def import_calibration(
    client: httpx.Client, rig_id: int, calibration: Calibration, mode: str, name: str = "truth"
) -> int:
    """A calibration (an exact one, from the renderer) imported and activated for a rig."""
    body = {"rig_id": rig_id, "name": name, "mode": mode, "activate": True}
    r = client.post(
        "/api/v1/calibrations/import", json=body | {"result": from_measurement(calibration)}
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def create_rig(client: TestClient, name: str, calibrated: bool = True) -> int:
    r = client.post(
        "/api/v1/rigs",
        json={"name": name, "cameras": [{"role": "c1", "width": 640, "height": 480}]},
    )
    assert r.status_code == 201, r.text
    rig_id = r.json()["id"]
    if calibrated:
        r = client.post("/api/v1/calibrations/import", json=calibration_body(rig_id))
        assert r.status_code == 201, r.text
    return rig_id


def create_recipe(
    client: TestClient,
    name: str,
    pipeline: str = "circle_gauge",
    params: dict[str, object] | None = None,
    features: list[dict[str, object]] | None = None,
) -> int:
    r = client.post(
        "/api/v1/recipes",
        json={
            "name": name,
            "pipeline": pipeline,
            "params": params or {},
            "features": features
            if features is not None
            else [{"name": "diameter", "nominal": 16.0, "lower_tol": -0.05, "upper_tol": 0.05}],
        },
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def upload_job(
    client: TestClient,
    recipe_id: int,
    rig_id: int,
    image: bytes,
    name: str = "part.png",
    headers: dict[str, str] | None = None,
    **fields: object,
) -> "object":
    return client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": recipe_id, "rig_id": rig_id, **fields},
        files=[("images", (name, image, "image/png"))],
        headers=headers or {},
    )


T = TypeVar("T")


def eventually(
    check: Callable[[], T], timeout: float = 20.0, interval: float = 0.05, what: str = ""
) -> T:
    """check()'s first truthy result, polled until ``timeout`` s: instead of a fixed sleep
    before an assert (too short on a busy machine, too long on an idle one)."""
    deadline = time.monotonic() + timeout
    while True:
        result = check()
        if result:
            return result
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout} s: {what or check} (last: {result!r})")
        time.sleep(interval)


def wait_for(
    client: TestClient, job_id: int, timeout: float = 60.0, statuses: set[str] = FINAL
) -> dict:
    last: dict = {}

    def ended() -> dict | None:
        last.update(client.get(f"/api/v1/jobs/{job_id}").json())
        return dict(last) if last["status"] in statuses else None

    try:
        return eventually(ended, timeout, 0.1)
    except AssertionError:
        raise AssertionError(f"job {job_id} still {last.get('status')} after {timeout} s") from None


def counts(client: TestClient) -> dict[str, int]:
    """How much is stored: jobs, recipes, rigs, calibrations."""
    return {
        "jobs": client.get("/api/v1/jobs", params={"limit": 1}).json()["total"],
        "recipes": len(client.get("/api/v1/recipes").json()),
        "rigs": len(client.get("/api/v1/rigs").json()),
        "calibrations": len(client.get("/api/v1/calibrations").json()),
    }
