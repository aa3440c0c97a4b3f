"""Calibration sessions over HTTP: create, upload views per camera, run as a job, read the
quality report, activate, export and import."""

import json
from datetime import datetime, timedelta

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.db.models import CalibrationSession
from app.services import target_check
from app.services.calibration_checks import rig_health
from app.services.rigs import get_rig
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, CameraPose
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import calibration_views
from tests.conftest import (
    calibration_body,
    create_rig,
    import_calibration,
    png,
    sqlite_only,
    wait_for,
)
from tests.test_calibration import REAL

# calibration sessions over HTTP: what is checked here does not depend on the database (SQLite only)
client = pytest.fixture(scope="module", name="client")(sqlite_only)

TARGET = {"kind": "chessboard", "cols": 9, "rows": 6, "pitch_mm": 25.0}


@pytest.fixture(scope="module")
def rendered() -> tuple[list, list]:
    cams = calibration_rig(2, scale=0.5)
    views = calibration_views(
        TargetSpec(),
        cams,
        9,
        SensorModel(noise_sigma_dn=2.0),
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


def test_stereo_session_end_to_end(client: TestClient, stereo_rig: int, rendered, tmp_path) -> None:  # type: ignore[no-untyped-def]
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
    blank = [png(np.full((480, 640), grey, np.uint8)) for grey in (140, 141)]  # not one file
    files += [("left99.png", blank[0]), ("right99.png", blank[1])]
    r = upload(client, cal_id, files)
    assert r.status_code == 201, r.text
    assert {v["camera_role"] for v in r.json()["views"]} == {"left", "right"}
    r = client.post(f"/api/v1/calibrations/{cal_id}/run")
    assert r.status_code == 202, r.text
    job = wait_for(client, r.json()["last_job"]["id"], timeout=120)
    assert job["status"] == "succeeded", job["error"]
    assert job["kind"] == "calibration" and job["recipe_id"] is None
    # its stages' times, as a measurement job gives them
    stages = job["stage_ms"]
    assert {"loading views", "detecting targets", "calibrating camera left"} <= set(stages)
    assert "calibrating camera pairs" in stages and all(ms >= 0 for ms in stages.values())
    cal = client.get(f"/api/v1/calibrations/{cal_id}").json()
    assert cal["status"] == "succeeded" and cal["verdict"] in ("good", "usable", "poor")
    K = np.array(cal["result"]["cameras"]["left"]["camera_matrix"])
    K0 = cams[0].intrinsics.camera_matrix
    assert abs(K[0, 0] / K0[0, 0] - 1) < 2e-3
    stereo = cal["quality"]["stereo"]["left-right"]
    assert abs(stereo["baseline_mm"] - 120.0) < 0.2 and stereo["row_error_rms_px"] < 0.2
    # the stored pose carries its covariance; the report states the baseline's sigma
    assert 0 < stereo["baseline_std_mm"] < 0.2
    pose_cov = np.array(cal["result"]["extrinsics"]["right"]["covariance"])
    n_params = len(cal["result"]["cameras"]["left"]["covariance_params"])
    assert pose_cov.shape == (6 + 2 * n_params, 6 + 2 * n_params)
    rejected = {(x["view"], x["reason"]) for x in cal["quality"]["cameras"]["left"]["rejected"]}
    assert ("left99.png", "not_found") in rejected
    residuals = cal["quality"]["cameras"]["left"]["residuals_px"]
    assert len(residuals) == len(views) and len(next(iter(residuals.values()))) == 54
    assert cal["quality"]["verdict"] == cal["verdict"] and cal["quality"]["rule"]

    # activate, export as OpenCV YAML, import it back
    assert client.post(f"/api/v1/calibrations/{cal_id}/activate").json()["is_active"] is True
    yml = client.get(f"/api/v1/calibrations/{cal_id}/export", params={"format": "yaml"})
    assert yml.status_code == 200 and "left_camera_matrix" in yml.text
    path = str(tmp_path / "export.yml")
    with open(path, "w") as f:
        f.write(yml.text)
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("left_camera_matrix").mat(), K)
    assert np.allclose(np.linalg.norm(fs.getNode("left_right_T").mat()), stereo["baseline_mm"])
    # what the file came from and how good it is travels with it
    assert int(fs.getNode("calibration_id").real()) == cal_id
    assert fs.getNode("verdict").string() == cal["verdict"]
    rms = cal["quality"]["cameras"]["left"]["rms_px"]
    assert fs.getNode("left_rms_px").real() == pytest.approx(rms)
    left = cal["result"]["cameras"]["left"]
    assert fs.getNode("left_covariance_params").string().split() == left["covariance_params"]
    assert np.allclose(fs.getNode("left_covariance").mat(), left["covariance"])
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
    assert as_json.json()["provenance"]["calibration_id"] == cal_id
    assert as_json.json()["provenance"]["verdict"] == cal["verdict"]
    # imported back over REST, the stereo pose keeps its covariance (the stitched positions'
    # calibration share needs it)
    r = client.post(
        "/api/v1/calibrations/import",
        json={"rig_id": stereo_rig, "name": "json round trip", "mode": "stereo"}
        | {"result": as_json.json()},
    )
    assert r.status_code == 201, r.text
    assert np.array_equal(r.json()["result"]["extrinsics"]["right"]["covariance"], pose_cov)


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
    assert "only 0 usable views (at least 2 needed)" in job["error"]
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


def test_cancelled_calibration_can_run_again(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from app.main import create_app
    from tests.conftest import make_settings

    with TestClient(create_app(make_settings(tmp_path, workers=0))) as c:
        rig = c.post(
            "/api/v1/rigs",
            json={"name": "r", "cameras": [{"role": "c1", "width": 64, "height": 48}]},
        ).json()["id"]
        cal_id = c.post("/api/v1/calibrations", json={"rig_id": rig, "name": "x"}).json()["id"]
        grey = [(f"c1_{k}.png", png(np.full((48, 64), 10 * k, np.uint8))) for k in range(4)]
        assert upload(c, cal_id, grey).status_code == 201
        job = c.post(f"/api/v1/calibrations/{cal_id}/run").json()["last_job"]
        assert c.get(f"/api/v1/calibrations/{cal_id}").json()["status"] == "queued"
        assert c.post(f"/api/v1/jobs/{job['id']}/cancel").json()["status"] == "cancelled"
        assert c.get(f"/api/v1/calibrations/{cal_id}").json()["status"] == "draft"
        assert c.post(f"/api/v1/calibrations/{cal_id}/run").status_code == 202


def test_targets_and_views_are_checked(client: TestClient, stereo_rig: int) -> None:
    r = client.post(
        "/api/v1/calibrations",
        json={
            "rig_id": stereo_rig,
            "name": "bad",
            "target": {"kind": "charuco", "cols": 9, "rows": 6, "pitch_mm": 10, "marker_mm": 30},
        },
    )
    assert r.status_code == 422 and "marker_mm" in r.json()["detail"]
    r = client.post(
        "/api/v1/calibrations",
        json={
            "rig_id": stereo_rig,
            "name": "bad",
            "target": {"kind": "chessboard", "dot_radius_mm": 3},
        },
    )
    assert r.status_code == 422 and "dot_radius_mm" in r.json()["detail"]
    cal_id = client.post(
        "/api/v1/calibrations", json={"rig_id": stereo_rig, "name": "dups"}
    ).json()["id"]
    image = png(np.zeros((480, 640), np.uint8))
    other = png(np.full((480, 640), 9, np.uint8))
    r = upload(client, cal_id, [("left_01.png", image), ("left-01.png", other)])
    assert r.status_code == 422 and r.json()["code"] == "duplicate_view"
    # the same content twice counts once: refused, in one upload or across two
    r = upload(client, cal_id, [("left_01.png", image), ("left_02.png", image)])
    assert r.status_code == 422 and r.json()["code"] == "duplicate_image"
    assert "'left_02.png' is the same image as 'left_01.png'" in r.json()["detail"]
    assert upload(client, cal_id, [("left_01.png", image)]).status_code == 201
    r = upload(client, cal_id, [("left_07.png", other), ("left_08.png", image)])
    assert r.status_code == 422 and r.json()["code"] == "duplicate_image"
    views = client.get(f"/api/v1/calibrations/{cal_id}").json()["views"]
    assert [v["filename"] for v in views] == ["left_01.png"]  # nothing of a refused upload
    r = client.post(
        "/api/v1/calibrations/import-yaml",
        data={"rig_id": stereo_rig, "name": "y"},
        files={
            "file": (
                "c.yml",
                b"%YAML:1.0\n---\nleft_camera_matrix: !!opencv-matrix\n"
                b"   rows: 3\n   cols: 3\n   dt: d\n   data: [1000., 0., 320., "
                b"0., 1000., 240., 0., 0., 1.]\nleft_image_width: 640\n"
                b"left_image_height: 480\nleft_R_cam_plane: !!opencv-matrix\n"
                b"   rows: 3\n   cols: 3\n   dt: d\n   data: [1., 0., 0., 0., "
                b"1., 0., 0., 0., 1.]\n",
            )
        },
    )
    assert r.status_code == 422 and "left_t_cam_plane" in r.json()["detail"]


def test_a_poor_calibration_is_activated_only_with_a_recorded_reason(client: TestClient) -> None:
    rig = create_rig(client, "verdicts", calibrated=False)
    ids = []
    for verdict in ("poor", "usable"):
        r = client.post("/api/v1/calibrations/import", json=calibration_body(rig, False))
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
        with client.app.state.ctx.db.transaction() as s:  # as a computed session rates it
            cal = s.get(CalibrationSession, ids[-1])
            cal.verdict, cal.quality = verdict, {"rule": f"c1: {verdict} (coverage 31 %)"}
    poor, usable = ids
    r = client.post(f"/api/v1/calibrations/{poor}/activate")
    assert r.status_code == 409 and r.json()["code"] == "calibration_poor"
    assert "coverage 31 %" in r.json()["detail"] and "accept_poor" in r.json()["detail"]
    assert not client.get(f"/api/v1/calibrations/{poor}").json()["is_active"]
    r = client.post(f"/api/v1/calibrations/{poor}/activate", json={"accept_poor": "  "})
    assert r.status_code == 409
    r = client.post(
        f"/api/v1/calibrations/{poor}/activate", json={"accept_poor": "line stop until Monday"}
    )
    assert r.status_code == 200, r.text
    got = client.get(f"/api/v1/calibrations/{poor}").json()
    assert got["is_active"] and got["activated_at"]
    assert got["activation_note"] == "rated poor, activated because: line stop until Monday"
    got = client.post(f"/api/v1/calibrations/{usable}/activate").json()
    assert got["is_active"] and got["activation_note"] == "rated usable: c1: usable (coverage 31 %)"


def test_a_capture_is_checked_before_calibrating(client: TestClient) -> None:
    """One image, the target found or the reason it was not, and the picture to look at."""
    left01 = (REAL / "left01.jpg").read_bytes()

    def check(data: bytes, target: dict | str | None = None) -> object:
        form = (
            {}
            if target is None
            else {"target": target if isinstance(target, str) else json.dumps(target)}
        )
        return client.post(
            "/api/v1/calibrations/detect", files={"image": ("left01.jpg", data)}, data=form
        )

    r = check(left01)
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["found"] and len(got["points_px"]) == 54 and got["sharpness"] > 0
    assert got["overlay"].startswith("data:image/png;base64,")
    wrong = check(left01, {"kind": "chessboard", "cols": 8, "rows": 6}).json()
    assert not wrong["found"] and wrong["reason"] == "not_found" and "8 x 6" in wrong["detail"]
    assert check(b"not an image").json()["code"] == "invalid_image"
    r = check(left01, "{not json")
    assert r.status_code == 422 and r.json()["code"] == "invalid_target"
    slots = target_check.CHECKS_AT_ONCE  # checks run in the web process: two at a time
    assert slots.acquire(blocking=False) and slots.acquire(blocking=False)
    try:
        r = check(left01)
        assert r.status_code == 429 and r.json()["code"] == "busy"
    finally:
        slots.release()
        slots.release()
    for bad in ({"cols": 1}, {"cols": 2, "rows": 5}):  # OpenCV's finders need 3 x 3
        r = check(left01, bad)
        assert r.status_code == 422 and r.json()["code"] == "invalid_target", bad


def test_a_pgm_capture_is_read(client: TestClient, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """PGM, as many machine-vision cameras' tools save it, 8 and 16 bit."""
    grey = cv2.imread(str(REAL / "left01.jpg"), cv2.IMREAD_GRAYSCALE)
    for pixels in (grey, grey.astype(np.uint16) * 257):
        path = tmp_path / "left01.pgm"
        assert cv2.imwrite(str(path), pixels)
        r = client.post(
            "/api/v1/calibrations/detect", files={"image": ("left01.pgm", path.read_bytes())}
        )
        assert r.status_code == 200, r.text
        assert r.json()["found"] and len(r.json()["points_px"]) == 54


def test_drift_checks_build_the_rigs_history(client: TestClient, rendered) -> None:  # type: ignore[no-untyped-def]
    """A few views checked against the rig's exact calibration are stable; against one whose
    right camera is turned by 0.1 degree they drift, the rig's history keeps both and the
    dashboard's health names the rig; a rig not confirmed for 30 days is stale."""
    cams, views = rendered
    r = client.post(
        "/api/v1/rigs",
        json={
            "name": "drift",
            "cameras": [{"role": c.role, "width": 640, "height": 480} for c in cams],
        },
    )
    rig = r.json()["id"]

    def calibration(turn_deg: float) -> Calibration:
        R = cams[1].R_world_cam.T @ cv2.Rodrigues(np.array([np.radians(turn_deg), 0.0, 0.0]))[0]
        pose = CameraPose("left", R, -cams[1].R_world_cam.T @ cams[1].t_world_cam)
        return Calibration({c.role: c.intrinsics for c in cams}, {}, {"right": pose})

    files = [
        ("images", (f"{c.role}{k:02d}.png", png(v.frames[c.role]), "image/png"))
        for k, v in enumerate(views[:4])
        for c in cams
    ]
    exact = import_calibration(client, rig, calibration(0.0), "stereo", "exact")
    r = client.post(f"/api/v1/calibrations/{exact}/checks", files=files)
    assert r.status_code == 201, r.text
    stable = r.json()
    assert stable["verdict"] == "stable", stable["rule"]
    assert stable["result"]["pairs"]["left-right"]["shots"] == 4
    assert stable["drift_px"] < 0.25 and len(stable["images"]) == 8
    turned = import_calibration(client, rig, calibration(0.1), "stereo", "turned")
    r = client.post(f"/api/v1/calibrations/{turned}/checks", files=files)
    assert r.status_code == 201, r.text
    assert r.json()["verdict"] == "drifting" and r.json()["drift_px"] > 0.5
    assert "left-right: epipolar error" in r.json()["rule"]
    history = client.get(f"/api/v1/rigs/{rig}/calibration-history").json()
    assert [c["id"] for c in history["calibrations"]] == [exact, turned]
    assert [len(c["checks"]) for c in history["calibrations"]] == [1, 1]
    assert history["alarm_px"] == 0.5 and history["health"]["state"] == "drifting"
    health = {h["rig_id"]: h for h in client.get("/api/v1/rigs/calibration-health").json()}
    assert health[rig]["state"] == "drifting" and "0.5 px" in health[rig]["message"]
    # back to the exact calibration: checked stable today, stale 31 days on
    assert client.post(f"/api/v1/calibrations/{exact}/activate").status_code == 200
    ctx = client.app.state.ctx
    with ctx.db.session() as s:
        assert rig_health(s, get_rig(s, rig), ctx.settings).state == "ok"
        later = history["calibrations"][0]["checks"][0]["created_at"]
        future = datetime.fromisoformat(later) + timedelta(days=31)
        stale = rig_health(s, get_rig(s, rig), ctx.settings, future)
        assert stale.state == "stale" and "limit 30 days" in stale.message
    # what cannot be checked says why, and nothing is stored
    blank = png(np.full((480, 640), 128, np.uint8))
    r = client.post(
        f"/api/v1/calibrations/{exact}/checks",
        files=[("images", ("left01.png", blank, "image/png"))],
    )
    assert r.status_code == 422 and r.json()["code"] == "target_not_found"
    r = client.post(
        f"/api/v1/calibrations/{exact}/checks",
        files=[("images", ("top01.png", blank, "image/png"))],
    )
    assert r.status_code == 422 and r.json()["code"] == "unknown_camera_role"
    assert len(client.get(f"/api/v1/calibrations/{exact}/checks").json()) == 1


def test_the_capture_guide_follows_the_uploads(
    client: TestClient, stereo_rig: int, rendered
) -> None:  # type: ignore[no-untyped-def]
    """Each uploaded view is looked at once: its tilt, the coverage so far, where the next
    view should go; a view without the target is named with the reason."""
    _, views = rendered
    r = client.post(
        "/api/v1/calibrations",
        json={"rig_id": stereo_rig, "name": "guided", "mode": "stereo", "target": TARGET},
    )
    cal_id = r.json()["id"]
    blank = png(np.full((480, 640), 128, np.uint8))
    files = [(f"left{k:02d}.png", png(v.frames["left"])) for k, v in enumerate(views[:3])]
    assert upload(client, cal_id, [*files, ("left09.png", blank)]).status_code == 201
    guide = {g["role"]: g for g in client.get(f"/api/v1/calibrations/{cal_id}/guide").json()}
    left, right = guide["left"], guide["right"]
    assert left["views"] == 3 and left["pending"] == 0 and not left["done"]
    assert list(left["not_found"]) == ["left09.png"]
    assert 0 < left["coverage"] < 1 and len(left["tilts_deg"]) == 3
    assert left["next_region"] in left["advice"] and "10 or more wanted" in left["advice"]
    assert right["views"] == 0 and "0 views so far" in right["advice"]
    with client.app.state.ctx.db.session() as s:  # kept: the next request detects nothing
        stored = s.get(CalibrationSession, cal_id)
        assert stored is not None and all(v.points is not None or v.not_found for v in stored.views)


def test_fit_options_are_checked_and_kept(client: TestClient, stereo_rig: int) -> None:
    body = {"rig_id": stereo_rig, "name": "held", "mode": "stereo", "camera_model": "pinhole"}
    held = {
        "fix_principal_point": True,
        "zero": ["tangential"],
        "camera_models": {"right": "pinhole_k3"},
    }
    r = client.post("/api/v1/calibrations", json=body | {"options": held})
    assert r.status_code == 201, r.text
    assert r.json()["options"] == held | {"fix_aspect_ratio": False}
    for options, says in (
        ({"zero": ["k5"]}, "no term k5"),
        ({"camera_models": {"middle": "fisheye"}}, "not a camera of the rig"),
        ({"camera_models": {"right": "fisheye"}}, "cannot be mixed"),
        (
            {"fix_aspect_ratio": True, "camera_models": {"left": "fisheye", "right": "fisheye"}},
            "aspect ratio",
        ),
    ):
        r = client.post("/api/v1/calibrations", json=body | {"options": options})
        assert r.status_code == 422 and r.json()["code"] == "invalid_options", r.text
        assert says in r.json()["detail"]
    r = client.post("/api/v1/calibrations", json=body | {"options": {"fix_focus": True}})
    assert r.status_code == 422 and "fix_focus" in r.text


def test_a_bad_image_is_refused_alone(client: TestClient, stereo_rig: int, rendered) -> None:  # type: ignore[no-untyped-def]
    """A wrong-sized or corrupt image among good ones is named and left out; the good ones
    are added. An upload of nothing but bad images adds nothing."""
    _, views = rendered
    cal_id = client.post(
        "/api/v1/calibrations", json={"rig_id": stereo_rig, "name": "mixed", "mode": "stereo"}
    ).json()["id"]
    good = [(f"left{k:02d}.png", png(v.frames["left"])) for k, v in enumerate(views[:2])]
    small = ("left07.png", png(np.zeros((240, 320), np.uint8)))
    cut = ("left08.png", good[0][1][:3000])
    r = upload(client, cal_id, [*good, small, cut])
    assert r.status_code == 201, r.text
    got = r.json()
    assert [v["filename"] for v in got["views"]] == ["left00.png", "left01.png"]
    refused = {x["filename"]: x for x in got["refused"]}
    assert refused["left07.png"]["code"] == "image_size_mismatch"
    assert "320x240" in refused["left07.png"]["detail"]
    assert refused["left08.png"]["code"] == "invalid_image"
    r = upload(client, cal_id, [small])
    assert r.status_code == 422 and r.json()["code"] == "image_size_mismatch"
    assert "no image of this upload was added" in r.json()["detail"]
    assert len(client.get(f"/api/v1/calibrations/{cal_id}").json()["views"]) == 2


def test_views_name_their_target(client: TestClient, stereo_rig: int, rendered) -> None:  # type: ignore[no-untyped-def]
    _, views = rendered
    body = {"rig_id": stereo_rig, "name": "two boards", "mode": "stereo", "target": TARGET}
    large = {"kind": "chessboard", "cols": 7, "rows": 6, "pitch_mm": 40.0}
    r = client.post("/api/v1/calibrations", json=body | {"extra_targets": [large]})
    assert r.status_code == 201, r.text
    cal_id = r.json()["id"]
    assert r.json()["extra_targets"][0]["cols"] == 7
    images = [
        ("images", (f"left{k:02d}.png", png(v.frames["left"]), "image/png"))
        for k, v in enumerate(views[:2])
    ]
    r = client.post(
        f"/api/v1/calibrations/{cal_id}/views", files=images, data={"targets": ["0", "1"]}
    )
    assert r.status_code == 201, r.text
    assert [v["target_index"] for v in r.json()["views"]] == [0, 1]
    guide = {g["role"]: g for g in client.get(f"/api/v1/calibrations/{cal_id}/guide").json()}
    # the second image shows the 9 x 6 board, not the 7 x 6 one it names
    assert guide["left"]["views"] == 1 and list(guide["left"]["not_found"]) == ["left01.png"]
    r = client.post(
        f"/api/v1/calibrations/{cal_id}/views",
        files=[("images", ("left05.png", png(views[5].frames["left"]), "image/png"))],
        data={"targets": ["2"]},
    )
    assert r.status_code == 422 and r.json()["code"] == "unknown_target"
    odd = {"kind": "chessboard", "cols": 7, "rows": 5, "pitch_mm": 25.0}
    r = client.post("/api/v1/calibrations", json=body | {"extra_targets": [odd]})
    assert r.status_code == 422 and r.json()["code"] == "invalid_target"
    assert "half a turn" in r.json()["detail"]
