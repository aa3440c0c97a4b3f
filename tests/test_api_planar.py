"""planar_gauge over HTTP gives the library's numbers: stacked frames, a calibration with its
covariance, features with tolerances and uncertainties."""

import dataclasses

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import TypeAdapter

from app.services.calibration_codec import from_measurement, to_measurement
from measurement.calibration.mono import View, calibrate_mono
from measurement.calibration.reference import reference_plane
from measurement.camera import Calibration
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.planar.recipe import PlanarGaugeParams
from measurement.synthetic.capture import shoot
from measurement.synthetic.cells import gauging
from measurement.synthetic.targets import _project, random_board_pose
from tests.conftest import import_calibration, png, sqlite_only, wait_for

# the planar pipeline over HTTP: what is checked here does not depend on the database (SQLite only)
client = pytest.fixture(scope="module", name="client")(sqlite_only)

BLOCK = gauging.GaugeBlock(60.0, 2.0, -4.0, 0.6, 2.9)


def corner_calibration(cam: gauging.RigCamera, ref_truth: dict) -> Calibration:
    """A calibration from noisy exact corners (0.05 px): it carries a covariance."""
    rng = np.random.default_rng(0)
    target = gauging.CALIBRATION_TARGET
    obj = target.object_points()
    views = []
    for k in range(8):
        px = _project(cam, *random_board_pose(target, [cam], rng), obj)[0]
        views.append(View(f"v{k}", px + rng.normal(0, 0.05, px.shape), obj))
    size = (cam.intrinsics.width, cam.intrinsics.height)
    intr = calibrate_mono(views, size, "pinhole", reject_outliers=False).intrinsics
    R_wb, t_wb = np.array(ref_truth["R_world_board"]), np.array(ref_truth["t_world_board"])
    px = _project(cam, R_wb, t_wb, obj)[0]
    plane, _ = reference_plane(
        View("ref", px + rng.normal(0, 0.05, px.shape), obj), intr, target.thickness_mm
    )
    return Calibration({"c1": intr}, {"c1": plane})


@pytest.fixture(scope="module")
def cell():
    cam = gauging.camera(0.5)
    _, ref_truth = gauging.reference_plane_setup(cam)
    rng = np.random.default_rng(1)
    scene = gauging.gauge_block_scene(BLOCK)
    frames = [shoot(scene, [cam], gauging.SENSOR, rng)[0]["c1"] for _ in range(3)]
    return cam, corner_calibration(cam, ref_truth), gauging.block_recipe(BLOCK, ref_truth), frames


def test_planar_job_over_http_matches_the_library(client: TestClient, cell) -> None:
    cam, calibration, params, frames = cell
    w, h = cam.intrinsics.width, cam.intrinsics.height
    r = client.post(
        "/api/v1/rigs",
        json={"name": "backlight", "cameras": [{"role": "c1", "width": w, "height": h}]},
    )
    rig = r.json()["id"]
    import_calibration(client, rig, calibration, "reference_plane")
    params_json = TypeAdapter(PlanarGaugeParams).dump_python(params, mode="json")
    features = [
        {"name": "length", "nominal": 60.0, "lower_tol": -0.01, "upper_tol": 0.01},
        {"name": "squareness", "nominal": 90.0, "lower_tol": -0.05, "upper_tol": 0.05},
    ]
    r = client.post(
        "/api/v1/recipes",
        json={
            "name": "block-60",
            "pipeline": "planar_gauge",
            "params": params_json,
            "features": features,
        },
    )
    assert r.status_code == 201, r.text
    recipe = r.json()["id"]
    r = client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": recipe, "rig_id": rig},
        files=[("images", (f"f{k}.png", png(f), "image/png")) for k, f in enumerate(frames)],
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    got = {f["name"]: f for f in job["results"]}

    # the library on the same frames and the calibration as stored
    stored = to_measurement(from_measurement(calibration))
    lib = get_pipeline("planar_gauge").run(
        [InputImage.of("c1", f"f{k}.png", f) for k, f in enumerate(frames)],
        stored,
        params,
        lambda f, s: None,
    )
    for f in lib.features:
        assert got[f.name]["measured"] == pytest.approx(f.value, abs=1e-12)
        assert got[f.name]["uncertainty"] == pytest.approx(f.uncertainty, rel=1e-9)
    length = got["length"]
    assert abs(length["measured"] - 60.0) < 0.005
    assert length["details"]["frames"] == 3
    assert length["details"]["u_calibration"] > 0
    assert length["decision"] in ("conforms", "not_proven") and length["passed"] is True
    assert job["verdict"] == "pass"
    assert set(job["stage_ms"]) == {"stack", "edges", "fit", "repeat", "uncertainty", "overlay"}
    names = [a["name"] for a in job["artifacts"]]
    assert names == ["planar_overlay.png", "scene.npz"]


def test_recipe_tolerance_on_an_unmeasured_feature_is_refused(client: TestClient, cell) -> None:
    params_json = TypeAdapter(PlanarGaugeParams).dump_python(cell[2], mode="json")
    r = client.post(
        "/api/v1/recipes",
        json={
            "name": "bad",
            "pipeline": "planar_gauge",
            "params": params_json,
            "features": [{"name": "diameter", "nominal": 1, "lower_tol": 0, "upper_tol": 1}],
        },
    )
    assert r.status_code == 422
    assert "it measures: length, squareness, flatness_left" in r.json()["detail"]
    broken = dataclasses.asdict(cell[2]) | {
        "measurements": [{"feature": "x", "kind": "angle", "regions": ["left"]}]
    }
    r = client.post(
        "/api/v1/recipes",
        json={"name": "bad", "pipeline": "planar_gauge", "params": broken, "features": []},
    )
    assert r.status_code == 422
    assert "angle needs regions with edges line+line" in r.json()["detail"]
