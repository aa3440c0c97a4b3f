"""The projection difference between two calibrations (mrcal's), and its endpoint."""

from dataclasses import replace

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from measurement.calibration.compare import projection_difference
from measurement.camera import CameraIntrinsics
from measurement.errors import InvalidInput
from measurement.synthetic.catalog import calibration_rig
from tests.conftest import calibration_body, create_rig, make_settings

CAMERA = calibration_rig(1, scale=0.5)[0].intrinsics  # 640 x 480, k1 -0.12, k2 0.08


def shifted(cam: CameraIntrinsics, dcx: float = 0.0, dk1: float = 0.0) -> CameraIntrinsics:
    K, d = cam.camera_matrix.copy(), cam.dist_coeffs.copy()
    K[0, 2] += dcx
    d[0] += dk1
    return replace(cam, camera_matrix=K, dist_coeffs=d, covariance=None, covariance_params=())


def test_identical_calibrations_differ_by_nothing() -> None:
    for fit in (True, False):
        d = projection_difference(CAMERA, CAMERA, fit_rotation=fit)
        assert d.max_px < 1e-6 and d.rotation_deg < 1e-6


def test_a_principal_point_shift_is_seen_as_it_is_or_as_the_turn_it_nearly_is() -> None:
    raw = projection_difference(CAMERA, shifted(CAMERA, dcx=1.0), fit_rotation=False)
    assert np.abs(raw.difference[..., 0] - 1.0).max() < 0.05
    assert np.abs(raw.difference[..., 1]).max() < 0.05
    # a turn of the camera by atan(1 / f) moves the pixels nearly alike: what is left is small
    fitted = projection_difference(CAMERA, shifted(CAMERA, dcx=1.0))
    f = CAMERA.camera_matrix[0, 0]
    assert fitted.rotation_deg == pytest.approx(np.degrees(np.arctan(1 / f)), rel=0.05)
    assert fitted.max_px < 0.1


def test_a_distortion_change_grows_towards_the_corners() -> None:
    d = projection_difference(CAMERA, shifted(CAMERA, dk1=0.01), fit_radius=0.3)
    ny, nx = d.magnitude.shape
    assert d.magnitude[ny // 2, nx // 2] < 0.02
    assert d.magnitude[0, 0] > 0.5 and d.max_px == pytest.approx(d.magnitude.max())


def test_calibrations_of_other_image_sizes_are_refused() -> None:
    other = replace(CAMERA, width=1280, height=960, covariance=None, covariance_params=())
    with pytest.raises(InvalidInput, match="image sizes"):
        projection_difference(CAMERA, other)
    with pytest.raises(InvalidInput, match="choose a larger one"):
        projection_difference(CAMERA, CAMERA, fit_radius=0.02)


def test_the_endpoint_compares_two_sessions_of_a_rig(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with TestClient(create_app(make_settings(tmp_path, workers=0))) as client:
        rig = create_rig(client, "compare", calibrated=False)
        first = calibration_body(rig, False)
        second = calibration_body(rig, False)
        second["result"]["cameras"]["c1"]["camera_matrix"][0][2] += 0.5
        ids = [
            client.post("/api/v1/calibrations/import", json=b).json()["id"] for b in (first, second)
        ]
        r = client.get(f"/api/v1/calibrations/{ids[0]}/compare", params={"other": ids[1]})
        assert r.status_code == 200, r.text
        (cam,) = r.json()["cameras"]
        assert cam["role"] == "c1" and cam["rotation_deg"] > 0 and cam["max_px"] < 0.1
        assert len(cam["dx"]) == len(cam["y"]) and len(cam["dx"][0]) == len(cam["x"])
        raw = client.get(
            f"/api/v1/calibrations/{ids[0]}/compare",
            params={"other": ids[1], "fit_rotation": False},
        ).json()["cameras"][0]
        assert raw["rms_px"] == pytest.approx(0.5, abs=0.01)
        same = client.get(f"/api/v1/calibrations/{ids[0]}/compare", params={"other": ids[0]})
        assert same.json()["cameras"][0]["max_px"] < 1e-6
        draft = client.post("/api/v1/calibrations", json={"rig_id": rig, "name": "d"}).json()
        r = client.get(f"/api/v1/calibrations/{ids[0]}/compare", params={"other": draft["id"]})
        assert r.status_code == 409 and r.json()["code"] == "calibration_not_ready"
        r = client.get(f"/api/v1/calibrations/{ids[0]}/compare", params={"other": 999})
        assert r.status_code == 404
