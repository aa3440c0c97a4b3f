"""flange_pose over HTTP, on SQLite and PostgreSQL: an approach of three stereo pairs uploaded
in one request gives the library's pose against a docking envelope, a row per frame, the
trajectory file, the overlays and the 3D scene."""

import numpy as np
import pytest
from fastapi.testclient import TestClient

from measurement.synthetic.cameras import true_calibration
from measurement.synthetic.cells import flange
from measurement.synthetic.sensor import SensorModel
from tests.conftest import import_calibration, png, wait_for

SCALE = 0.25
APPROACH = ((1500.0, 12.0), (1350.0, 10.0), (1200.0, 8.0))  # (distance mm, tilt deg)
COLOURS = {"hsv_lower": [170, 100, 60], "hsv_upper": [15, 255, 255]}


@pytest.fixture(scope="module")
def approach() -> list[dict[str, np.ndarray]]:
    cams = flange.rig(scale=SCALE)
    rng = np.random.default_rng(4)
    return [
        flange.capture(
            flange.FlangeSpec(d, tilt, 0.0), cams, SensorModel(noise_sigma_dn=2.0), rng
        ).frames
        for d, tilt in APPROACH
    ]


def _setup(client: TestClient, name: str) -> tuple[int, int]:
    cams = flange.rig(scale=SCALE)
    w, h = cams[0].intrinsics.width, cams[0].intrinsics.height
    r = client.post(
        "/api/v1/rigs",
        json={"name": name, "cameras": [{"role": c.role, "width": w, "height": h} for c in cams]},
    )
    assert r.status_code == 201, r.text
    rig = r.json()["id"]
    import_calibration(client, rig, true_calibration(cams), "stereo")
    envelope = [  # where the arm may dock: 1.2 m +- 20 mm, tilted at most 10 deg
        {"name": "range", "nominal": 1200.0, "lower_tol": -20.0, "upper_tol": 20.0},
        {"name": "normal_tilt", "nominal": 0.0, "upper_tol": 10.0},
        {"name": "diameter", "nominal": 250.0, "lower_tol": -2.0, "upper_tol": 2.0},
    ]
    r = client.post(
        "/api/v1/recipes",
        json={"name": name, "pipeline": "flange_pose", "params": COLOURS, "features": envelope},
    )
    assert r.status_code == 201, r.text
    return rig, r.json()["id"]


def test_an_approach_over_http(client: TestClient, approach) -> None:
    rig, recipe = _setup(client, "flange-approach")
    files, data = [], {"recipe_id": str(recipe), "rig_id": str(rig)}
    roles, groups = [], []
    for k, frames in enumerate(approach):
        for role, px in frames.items():
            files.append(("images", (f"f{k}_{role}.png", png(px), "image/png")))
            roles.append(role)
            groups.append(str(k))
    r = client.post(
        "/api/v1/jobs/upload",
        data={**data, "roles": roles, "groups": groups},
        files=files,
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job
    features = {f["name"]: f for f in job["results"]}
    assert features["range"]["measured"] == pytest.approx(1200.0, abs=1.0)
    assert features["range"]["decision"] == "conforms"
    assert features["normal_tilt"]["measured"] == pytest.approx(8.0, abs=0.2)
    assert features["diameter"]["measured"] == pytest.approx(250.0, abs=0.5)
    assert job["decision"] == "conforms"
    for k, (d, _) in enumerate(APPROACH):
        row = features[f"frame_{k}.range"]
        assert row["measured"] == pytest.approx(d, abs=2.0)
    names = {a["name"] for a in job["artifacts"]}
    assert {"scene.npz", "trajectory.csv", "left_ring.png", "right_ring.png"} <= names
    pipelines = {p["name"]: p for p in client.get("/api/v1/pipelines").json()}
    assert "approach" in {s["id"] for s in pipelines["flange_pose"]["sections"]}


def test_a_pair_without_a_ring_fails_with_the_reason(client: TestClient, approach) -> None:
    rig, _ = _setup(client, "flange-no-ring")
    r = client.post(
        "/api/v1/recipes",
        json={
            "name": "flange-green",
            "pipeline": "flange_pose",
            "params": {"hsv_lower": [50, 100, 60], "hsv_upper": [70, 255, 255]},
            "features": [],
        },
    )
    assert r.status_code == 201, r.text
    files = [("images", (f"{role}.png", png(px), "image/png")) for role, px in approach[0].items()]
    r = client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": str(r.json()["id"]), "rig_id": str(rig), "roles": ["left", "right"]},
        files=files,
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"], timeout=60)
    assert job["status"] == "failed"
    assert "no ring found" in job["error"]
