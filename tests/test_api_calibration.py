"""Calibration sessions over HTTP: create, upload views per camera, run as a job, read the
quality report, activate, export and import."""

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from measurement.calibration.target import TargetSpec
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import calibration_views
from tests.conftest import png, wait_for

TARGET = {"kind": "chessboard", "cols": 9, "rows": 6, "pitch_mm": 25.0}


@pytest.fixture(scope="module")
def rendered() -> tuple[list, list]:
    cams = calibration_rig(2, scale=0.5)
    views = calibration_views(
        TargetSpec(),
        cams,
        9,
        SensorModel(blur_sigma_px=0.8, noise_sigma_dn=2.0),
        np.random.default_rng(21),
        tilt_max_deg=45,
        fill=(0.45, 0.7),
    )
    return cams, views


@pytest.fixture(scope="module")
def stereo_rig(client: TestClient) -> int:
    r = client.post(
        "/api/v1/rigs",
        json={
            "name": "stereo-cal",
            "cameras": [
                {"role": "left", "width": 640, "height": 480},
                {"role": "right", "width": 640, "height": 480},
            ],
        },
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def upload(client: TestClient, cal_id: int, files: list[tuple[str, bytes]]) -> object:
    return client.post(
        f"/api/v1/calibrations/{cal_id}/views",
        files=[("images", (n, data, "image/png")) for n, data in files],
    )


def test_stereo_session_end_to_end(client: TestClient, stereo_rig: int, rendered) -> None:  # type: ignore[no-untyped-def]
    cams, views = rendered
    r = client.post(
        "/api/v1/calibrations",
        json={
            "rig_id": stereo_rig,
            "name": "cell 1",
            "mode": "stereo",
            "camera_model": "pinhole",
            "target": TARGET,
        },
    )
    assert r.status_code == 201, r.text
    cal_id = r.json()["id"]
    assert r.json()["status"] == "draft"
    files = [
        (f"{c.role}{k:02d}.png", png(v.frames[c.role])) for k, v in enumerate(views) for c in cams
    ]
    blank = png(np.full((480, 640), 140, np.uint8))
    files += [("left99.png", blank), ("right99.png", blank)]
    r = upload(client, cal_id, files)
    assert r.status_code == 201, r.text
    assert {v["camera_role"] for v in r.json()["views"]} == {"left", "right"}
    r = client.post(f"/api/v1/calibrations/{cal_id}/run")
    assert r.status_code == 202, r.text
    job = wait_for(client, r.json()["last_job"]["id"], timeout=120)
    assert job["status"] == "succeeded", job["error"]
    assert job["kind"] == "calibration" and job["recipe_id"] is None
    cal = client.get(f"/api/v1/calibrations/{cal_id}").json()
    assert cal["status"] == "succeeded" and cal["verdict"] in ("good", "usable", "poor")
    K = np.array(cal["result"]["cameras"]["left"]["camera_matrix"])
    K0 = cams[0].intrinsics.camera_matrix
    assert abs(K[0, 0] / K0[0, 0] - 1) < 2e-3
    stereo = cal["quality"]["stereo"]["left-right"]
    assert abs(stereo["baseline_mm"] - 120.0) < 0.2 and stereo["row_error_rms_px"] < 0.2
    rejected = {(x["view"], x["reason"]) for x in cal["quality"]["cameras"]["left"]["rejected"]}
    assert ("left99.png", "not_found") in rejected
    residuals = cal["quality"]["cameras"]["left"]["residuals_px"]
    assert len(residuals) == len(views) and len(next(iter(residuals.values()))) == 54
    assert cal["quality"]["verdict"] == cal["verdict"] and cal["quality"]["rule"]

    # activate, export as OpenCV YAML, import it back
    assert client.post(f"/api/v1/calibrations/{cal_id}/activate").json()["is_active"] is True
    yml = client.get(f"/api/v1/calibrations/{cal_id}/export", params={"format": "yaml"})
    assert yml.status_code == 200 and "left_camera_matrix" in yml.text
    path = "/tmp/cellgauge-export-test.yml"
    with open(path, "w") as f:
        f.write(yml.text)
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("left_camera_matrix").mat(), K)
    assert np.allclose(np.linalg.norm(fs.getNode("left_right_T").mat()), stereo["baseline_mm"])
    fs.release()
    r = client.post(
        "/api/v1/calibrations/import-yaml",
        data={"rig_id": stereo_rig, "name": "round trip"},
        files={"file": ("cal.yml", yml.content)},
    )
    assert r.status_code == 201, r.text
    assert np.allclose(r.json()["result"]["cameras"]["left"]["camera_matrix"], K)
    as_json = client.get(f"/api/v1/calibrations/{cal_id}/export", params={"format": "json"})
    assert as_json.json()["cameras"]["right"] == cal["result"]["cameras"]["right"]


def test_wrong_pattern_size_fails_with_the_files_named(
    client: TestClient, stereo_rig: int, rendered
) -> None:  # type: ignore[no-untyped-def]
    cams, views = rendered
    r = client.post(
        "/api/v1/calibrations",
        json={
            "rig_id": stereo_rig,
            "name": "wrong size",
            "mode": "stereo",
            "target": {**TARGET, "cols": 8},
        },
    )
    cal_id = r.json()["id"]
    upload(
        client,
        cal_id,
        [
            (f"{c.role}{k:02d}.png", png(v.frames[c.role]))
            for k, v in enumerate(views[:5])
            for c in cams
        ],
    )
    job_id = client.post(f"/api/v1/calibrations/{cal_id}/run").json()["last_job"]["id"]
    job = wait_for(client, job_id, timeout=60)
    assert job["status"] == "failed"
    assert "usable views (at least 4 needed)" in job["error"]
    assert "no chessboard of 8 x 6 found" in job["error"] and "left0" in job["error"]
    assert client.get(f"/api/v1/calibrations/{cal_id}").json()["status"] == "failed"


def test_bad_calibration_requests(client: TestClient, stereo_rig: int) -> None:
    cal_id = client.post(
        "/api/v1/calibrations", json={"rig_id": stereo_rig, "name": "empty", "mode": "stereo"}
    ).json()["id"]
    r = client.post(f"/api/v1/calibrations/{cal_id}/run")
    assert r.status_code == 422 and r.json()["code"] == "too_few_views"
    r = upload(client, cal_id, [("cam7_01.png", png(np.zeros((480, 640), np.uint8)))])
    assert r.status_code == 422 and "cam7_01.png" in r.json()["detail"]
    assert client.get(f"/api/v1/calibrations/{cal_id}").json()["views"] == []
    r = client.get(f"/api/v1/calibrations/{cal_id}/export")
    assert r.status_code == 409 and r.json()["code"] == "calibration_not_ready"
    mono = client.post(
        "/api/v1/rigs",
        json={"name": "one-cam", "cameras": [{"role": "c1", "width": 64, "height": 48}]},
    ).json()["id"]
    r = client.post("/api/v1/calibrations", json={"rig_id": mono, "name": "x", "mode": "stereo"})
    assert r.status_code == 422 and r.json()["code"] == "rig_too_small"
