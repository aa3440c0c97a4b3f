"""hole_array over HTTP: a three-station stereo job uploaded in one multipart request gives
the library's numbers, with per-station results, stage timings and stage images; images
without their stations are refused before a job exists."""

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import TypeAdapter

from app.services.calibration_codec import from_measurement, to_measurement
from app.viewer.scene_codec import decode_scene
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.synthetic.cameras import true_calibration
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import hole_plate
from measurement.synthetic.sensor import SensorModel
from tests.conftest import counts, import_calibration, png, sqlite_only, wait_for

# the stereo pipeline over HTTP: what is checked here does not depend on the database (SQLite only)
client = pytest.fixture(scope="module", name="client")(sqlite_only)

SCALE = 0.25
SENSOR = SensorModel(noise_sigma_dn=2.0)
TURNS = (1.2, -0.8, 0.5)
# a thin plate: the HTTP path is what is tested here (test_holes measures bores' walls)
BUILD = hole_plate.PlateBuild(thickness_mm=0.0)


@pytest.fixture(scope="module")
def cell():
    cams = hole_plate.rig(SCALE)
    flaws = hole_plate.PlateFlaws.random(np.random.default_rng(12))
    rng = np.random.default_rng(3)
    frames = {
        k: {
            role: exposure(r, SENSOR, rng)
            for role, r in hole_plate.station_radiances(
                k, cams, flaws, TURNS[k], build=BUILD
            ).items()
        }
        for k in range(3)
    }
    return cams, true_calibration(cams), frames


def _setup(client: TestClient, cell, rig_name: str) -> tuple[int, int]:
    """A stereo rig with the exact calibration active, and a recipe with tolerances."""
    cams, calibration, _ = cell
    w, h = cams[0].intrinsics.width, cams[0].intrinsics.height
    r = client.post(
        "/api/v1/rigs",
        json={
            "name": rig_name,
            "cameras": [{"role": c.role, "width": w, "height": h} for c in cams],
        },
    )
    assert r.status_code == 201, r.text
    rig = r.json()["id"]
    import_calibration(client, rig, calibration, "stereo")
    features = [
        {"name": "hole_01.position", "nominal": 0.0, "lower_tol": 0.0, "upper_tol": 0.2},
        {"name": "hole_06.diameter", "nominal": 10.0, "lower_tol": -0.05, "upper_tol": 0.05},
        {"name": "pitch_01_02", "nominal": 65.0, "lower_tol": -0.05, "upper_tol": 0.05},
        {"name": "flatness", "nominal": 0.0, "lower_tol": 0.0, "upper_tol": 0.05},
    ]
    r = client.post(
        "/api/v1/recipes",
        json={
            "name": "plate-12",
            "pipeline": "hole_array",
            "params": hole_plate.recipe_params(cams[0], build=BUILD),
            "features": features,
        },
    )
    assert r.status_code == 201, r.text
    return rig, r.json()["id"]


def _files(frames) -> list:
    return [
        ("images", (f"s{k}_{role}.png", png(px), "image/png"))
        for k, f in frames.items()
        for role, px in f.items()
    ]


def test_three_stations_over_http_match_the_library(client: TestClient, cell) -> None:
    cams, calibration, frames = cell
    rig, recipe = _setup(client, cell, "weld-cell")
    r = client.post(
        "/api/v1/jobs/upload",
        data={
            "recipe_id": recipe,
            "rig_id": rig,
            "part_serial": "M-7",
            "roles": [role for f in frames.values() for role in f],
            "groups": [k for k, f in frames.items() for _ in f],
        },
        files=_files(frames),
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"], timeout=180)
    assert job["status"] == "succeeded", job["error"]
    assert [i["group"] for i in job["inputs"]] == [0, 0, 1, 1, 2, 2]
    got = {f["name"]: f for f in job["results"]}

    stored = to_measurement(from_measurement(calibration))
    pipe = get_pipeline("hole_array")
    params = TypeAdapter(pipe.params_type).validate_python(
        hole_plate.recipe_params(cams[0], build=BUILD)
    )
    images = [
        InputImage.of(role, f"s{k}_{role}.png", px, k)
        for k, f in frames.items()
        for role, px in f.items()
    ]
    lib = pipe.run(images, stored, params, lambda f, s: None)
    assert len(got) == len(lib.features)
    for f in lib.features:
        if f.value is not None:
            assert got[f.name]["measured"] == pytest.approx(f.value, abs=1e-9), f.name
            u = None if f.uncertainty is None else pytest.approx(f.uncertainty, rel=1e-6)
            assert got[f.name]["uncertainty"] == u, f.name
        else:
            assert got[f.name]["measured"] is None
            assert got[f.name]["not_measured"] == f.not_measured

    # against the truth: the exact calibration leaves the pipeline's own error
    for k in range(3):
        station = got[f"station_{k}.holes"]
        assert station["measured"] >= 6 and station["details"]["status"] == "ok"
    # station 1 sees most holes: the others are stitched onto it through the holes they share
    assert got["station_1.holes"]["details"]["stitch"].startswith("base")
    assert got["station_0.holes"]["details"]["shared_holes"] == "02 03 08 09"
    assert got["station_2.holes"]["details"]["shared_holes"] == "04 05 10 11"
    assert got["station_2.holes"]["details"]["stitch_rms_mm"] < 0.02
    pitch = got["pitch_01_02"]
    assert abs(pitch["measured"] - 65.0) < 0.005 and pitch["passed"] is True
    assert abs(got["hole_06.diameter"]["measured"] - 10.0) < 0.005
    assert got["hole_01.position"]["measured"] < 0.01 and got["hole_01.position"]["passed"]
    assert got["flatness"]["measured"] < 0.03
    assert job["verdict"] == "pass" and job["part_serial"] == "M-7"

    # stage timings and debugging images
    stages = {
        f"station{k}.{s}" for k in range(3) for s in ("extract", "stereo", "rims", "identify")
    }
    assert set(job["stage_ms"]) == stages | {"stitch", "features", "overlay", "scene"}
    assert all(v >= 0 for v in job["stage_ms"].values())
    names = {a["name"] for a in job["artifacts"]}
    assert {f"station{k}_holes.png" for k in range(3)} <= names
    assert {f"station{k}_{c.role}_stages.png" for k in range(3) for c in cams} <= names

    # the 3D view, in the part frame: the holes as measured, the cameras where they were
    art = {a["name"]: a for a in job["artifacts"]}
    scene = decode_scene(client.get(art["scene.npz"]["url"]).content)
    assert scene.frame == "part"
    for d in scene.deviations:
        hole = d.name.split()[1]
        assert d.measured == pytest.approx([got[f"hole_{hole}.{a}"]["measured"] for a in "xyz"])
    assert len(scene.deviations) == 12 and len(scene.curves) == 12
    assert scene.planes[0].feature == "flatness"
    for k in range(3):
        R, t = hole_plate.station_pose(k, turn_deg=TURNS[k])
        for c in cams:
            true_centre = R.T @ (c.t_world_cam - t)  # the camera's centre in the part frame
            shown = next(s for s in scene.cameras if s.role == f"station {k} {c.role}")
            assert np.linalg.norm(shown.t_scene_cam - true_centre) < 0.2
            true_axis = R.T @ c.R_world_cam[:, 2]
            assert shown.R_scene_cam[:, 2] @ true_axis > np.cos(np.deg2rad(0.05))


def test_images_without_their_stations_are_refused(client: TestClient, cell) -> None:
    _, _, frames = cell
    rig, recipe = _setup(client, cell, "weld-cell-2")
    before = counts(client)
    roles = [role for f in frames.values() for role in f]
    r = client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": recipe, "rig_id": rig, "roles": roles},
        files=_files(frames),
    )
    assert r.status_code == 422
    body = r.json()
    assert body["code"] == "duplicate_station_image"
    assert "'s0_left.png' and 's1_left.png' are both camera 'left' at station 0" in body["detail"]
    r = client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": recipe, "rig_id": rig, "roles": roles, "stations": [0, 1]},
        files=_files(frames),
    )
    assert r.status_code == 422 and r.json()["code"] == "groups_mismatch"
    assert "got 2 groups for 6 images" in r.json()["detail"]  # "stations": the former name
    assert counts(client)["jobs"] == before["jobs"]
