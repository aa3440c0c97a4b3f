"""The README's first command: `cellgauge serve --demo` seeds data and measures three parts."""

from fastapi.testclient import TestClient

from app.demo import HOLES
from app.main import create_app
from tests.conftest import make_settings, wait_for


def test_demo_measures_its_three_parts_once(tmp_path) -> None:  # type: ignore[no-untyped-def]
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings, demo=True)) as c:
        jobs = c.get("/api/v1/jobs").json()["items"]
        assert len(jobs) == len(HOLES)
        done = {j["part_serial"]: wait_for(c, j["id"]) for j in jobs}
    for i, (_, diameter) in enumerate(HOLES):
        job = done[f"DEMO-{i + 1:03d}"]
        measured = next(r for r in job["results"] if r["name"] == "diameter")["measured"]
        assert abs(measured - diameter) < 0.005
        assert job["verdict"] == ("pass" if abs(diameter - 16.0) <= 0.05 else "fail")
    with TestClient(create_app(settings, demo=True)) as c:  # a restart seeds nothing twice
        assert c.get("/api/v1/jobs").json()["total"] == len(HOLES)
