"""sphere_target (paper 003) over HTTP, on SQLite and PostgreSQL: a three-camera rig with its
exact bundle-adjusted calibration, the artefact uploaded as its CMM report and a recipe made
from what the API gives back for it; a single image set measures the TCP, a path job of three
stops with the robot's TCP log reports each stop's error and ISO 9283; a log that is no CSV,
a log a recipe cannot use, a missing log, a log that misses a stop and stops without times
are refused with the reason, and nothing stored is lost.

The frames are sphere_frames' (rendered once per process: both databases share them)."""

from functools import cache

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy.spatial.transform import Rotation

from app.viewer.scene_codec import decode_scene
from tests.conftest import counts, import_calibration, png, wait_for
from tests.support import sphere_frames as sf

STOPS = range(3)
SINGLE, PATH = "sphere-pose", "sphere-path"
NOT_CSV = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"  # a picture sent as the log


@cache
def frame_png(k: int, role: str) -> bytes:
    return png(sf.stop_frames(k)[role])


@pytest.fixture(scope="module")
def cell(client: TestClient) -> dict[str, int]:
    """The rig, its calibration, the artefact and a single-pose and a path recipe."""
    r = client.post("/api/v1/rigs", json=sf.rig_body())
    assert r.status_code == 201, r.text
    rig = r.json()["id"]
    cal = import_calibration(client, rig, sf.sphere_cell().calibration, "multi")
    r = client.post(
        "/api/v1/artefacts/upload",
        data={"name": "robot-target", "description": "CMM, twice"},
        files=[("file", ("cmm.csv", sf.cmm_report(), "text/csv"))],
    )
    assert r.status_code == 201, r.text
    artefact = client.get(f"/api/v1/artefacts/{r.json()['id']}").json()
    params = {"spheres": artefact["spheres"], "tool_offset_mm": list(sf.TOOL_MM)}
    recipes = {}
    for name, path, features in (
        (SINGLE, False, [{"name": "spheres_used", "nominal": 11, "lower_tol": -5}]),
        (PATH, True, [{"name": "iso9283.AP_p", "nominal": 0.0, "upper_tol": 1.0}]),
    ):
        r = client.post(
            "/api/v1/recipes",
            json={
                "name": name,
                "pipeline": "sphere_target",
                "params": params | {"path": path},
                "features": features,
            },
        )
        assert r.status_code == 201, r.text
        recipes[name] = r.json()["id"]
    return {"rig": rig, "calibration": cal, "artefact": artefact["id"], **recipes}


def upload(
    client: TestClient,
    cell: dict,
    recipe: str,
    stops: range,
    log: bytes | None = None,
    timed: bool = True,
) -> httpx.Response:
    """A job of the stops' images (every camera's, stop k at 10 k s) and the log."""
    data: dict[str, object] = {"recipe_id": cell[recipe], "rig_id": cell["rig"]}
    files, roles, groups, times = [], [], [], []
    for k in stops:
        for c in sf.sphere_cell().cameras:
            files.append(("images", (f"{c.role}_{k}.png", frame_png(k, c.role), "image/png")))
            roles.append(c.role)
            groups.append(k)
            times.append(10.0 * k)
    data |= {"roles": roles, "groups": groups}
    if timed:
        data["timestamps"] = times
    if log is not None:
        files.append(("files", ("tcp.csv", log, "text/csv")))
        data["file_kinds"] = ["robot_log"]
    return client.post("/api/v1/jobs/upload", data=data, files=files)


def measured(client: TestClient, r: httpx.Response) -> dict:
    assert r.status_code == 201, r.text
    return wait_for(client, r.json()["id"], timeout=180)


def results(job: dict) -> dict[str, dict]:
    return {f["name"]: f for f in job["results"]}


def artifacts(job: dict) -> dict[str, dict]:
    return {a["name"]: a for a in job["artifacts"]}


def assert_error(r: httpx.Response, status: int, code: str, *words: str) -> None:
    assert r.status_code == status, r.text
    body = r.json()
    assert body["code"] == code, body
    for w in words:
        assert w in body["detail"], body["detail"]


def assert_failed(job: dict, *words: str) -> None:
    """The job failed on what it was given (not a fault of the service), saying why."""
    assert (job["status"], job["error_code"]) == ("failed", "invalid_input"), job
    for w in words:
        assert w in job["error"], job["error"]
    assert job["results"] == [] and job["artifacts"] == []


def test_the_artefact_and_the_calibration_as_stored(client: TestClient, cell: dict) -> None:
    art = client.get(f"/api/v1/artefacts/{cell['artefact']}").json()
    true = sf.sphere_cell().artefact
    assert [s["id"] for s in art["spheres"]] == [str(i) for i in range(1, 12)]
    assert np.array_equal([[s["x"], s["y"], s["z"]] for s in art["spheres"]], true.centres)
    assert [s["diameter"] for s in art["spheres"]] == true.diameters.tolist()
    assert art["design_check"]["ok"] is True, art["design_check"]["warnings"]
    cal = client.get(f"/api/v1/calibrations/{cell['calibration']}").json()
    assert cal["is_active"] and sorted(cal["result"]["cameras"]) == ["c1", "c2", "c3"]
    assert cal["result"]["rig"]["method"] == "bundle"  # the pipeline checks how it was solved
    assert sorted(cal["result"]["extrinsics"]) == ["c2", "c3"]


def test_one_image_set_measures_the_tcp(client: TestClient, cell: dict) -> None:
    job = measured(client, upload(client, cell, SINGLE, range(1)))
    assert job["status"] == "succeeded", job["error"]
    assert job["decision"] == "conforms", job["results"]
    f = results(job)
    R_true, tcp = sf.true_tcp(0)
    for axis, name in enumerate(("tcp_x", "tcp_y", "tcp_z")):
        assert f[name]["unit"] == "mm" and 0 < f[name]["uncertainty"] < 0.3
        assert f[name]["measured"] == pytest.approx(tcp[axis], abs=0.2), name
    turn = Rotation.from_euler("xyz", [f[f"tcp_r{a}"]["measured"] for a in "xyz"], degrees=True)
    assert np.rad2deg((turn * Rotation.from_matrix(R_true).inv()).magnitude()) < 0.05
    assert f["spheres_used"]["measured"] >= 9
    assert f["length_error_rms"]["measured"] < 0.15
    assert sum(1 for n in f if n.startswith("sphere_") and n.endswith(".residual")) == 11
    assert not any(n.startswith(("stop_", "iso9283.", "path.")) for n in f)
    [tcp_vector] = job["vectors"]
    assert tcp_vector["name"] == "tcp" and tcp_vector["frame"] == "rig"
    arts = artifacts(job)
    assert {"c1_spheres.png", "c2_spheres.png", "c3_spheres.png", "scene.npz"} <= set(arts)
    assert {arts[f"c{k}_spheres.png"]["kind"] for k in (1, 2, 3)} == {"overlay"}
    assert "stop_errors.csv" not in arts
    scene = decode_scene(client.get(f"/api/v1/blobs/{arts['scene.npz']['blob_sha256']}").content)
    assert len(scene.spheres) >= 9 and len(scene.cameras) == 3
    assert {s["id"] for s in job["sections"]} >= {"spheres", "stops", "path", "iso9283"}


def test_a_path_job_with_the_robot_log(client: TestClient, cell: dict) -> None:
    log, _ = sf.robot_log(STOPS)
    job = measured(client, upload(client, cell, PATH, STOPS, log))
    assert job["status"] == "succeeded", job["error"]
    f = results(job)
    for k in STOPS:
        stop = f[f"stop_{k}.position_error"]
        assert stop["details"]["status"] == "ok"
        assert 0 <= stop["measured"] < 1.0 and stop["uncertainty"] < 0.3
        assert {"dx", "dy", "dz", "orientation_error"} <= set(stop["details"])
    assert f["iso9283.AP_p"]["decision"] == "conforms"  # within 1 mm
    assert f["iso9283.AP_orientation"]["measured"] is not None
    assert "visited twice" in f["iso9283.RP_l"]["not_measured"]  # each pose once
    assert f["path.alignment_rms"]["measured"] < 0.5
    assert {f"pose_{j}.AP_p" for j in (1, 2, 3)} <= set(f)
    # the images with their stops and times, the log as the job's file input
    inputs = job["inputs"]
    assert [(i["kind"], i["group"], i["timestamp_s"]) for i in inputs[:3]] == [
        ("image", 0, 0.0)
    ] * 3
    log_input = inputs[-1]
    assert (log_input["kind"], log_input["role"], log_input["filename"]) == (
        "robot_log",
        "",
        "tcp.csv",
    )
    assert client.get(f"/api/v1/blobs/{log_input['sha256']}").content == log
    arts = artifacts(job)
    assert {"stop_errors.csv", "scene.npz", "c1_spheres.png", "c3_spheres.png"} <= set(arts)
    csv = client.get(f"/api/v1/jobs/{job['id']}/artifacts/{arts['stop_errors.csv']['id']}")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.strip().split("\n")
    assert lines[0].startswith("stop,time_s,x_log_mm") and len(lines) == len(STOPS) + 1
    assert [float(line.split(",")[1]) for line in lines[1:]] == [10.0 * k for k in STOPS]
    scene = decode_scene(client.get(f"/api/v1/blobs/{arts['scene.npz']['blob_sha256']}").content)
    assert len(scene.cameras) == 3 and len(scene.spheres) >= 9


def test_logs_that_cannot_be_used_are_refused_and_nothing_is_lost(
    client: TestClient, cell: dict
) -> None:
    listed = client.get("/api/v1/jobs", params={"limit": 500}).json()["items"]
    before = {j["id"]: client.get(f"/api/v1/jobs/{j['id']}").json() for j in listed}
    stored = counts(client)
    # refused before the job exists: a log that is no CSV, or no TCP log
    r = upload(client, cell, PATH, STOPS, NOT_CSV)
    assert_error(r, 422, "file_refused", "sphere-path", "tcp.csv", "not UTF-8 text", "CSV")
    r = upload(client, cell, PATH, STOPS, b"t,x,y,z\n0,0,0,0\n1,3,4,0\n")
    assert_error(r, 422, "file_refused", "header lacks qw, qx, qy, qz")
    assert counts(client) == stored
    # what the recipe decides fails the job, saying why: a log for single poses, a path
    # without its log, a log that misses a stop, untimed stops the log cannot be matched to
    log, _ = sf.robot_log(range(2))  # stops 0 and 1: -1 s to 11 s
    assert_failed(
        measured(client, upload(client, cell, SINGLE, range(1), log)),
        "measures single poses",
        "needs a path recipe",
    )
    assert_failed(
        measured(client, upload(client, cell, PATH, range(1))), "needs the robot's TCP log"
    )
    assert_failed(
        measured(client, upload(client, cell, PATH, STOPS, log)),
        "runs from -1 s to 11 s",
        "does not cover 1 stop(s), the first at 20 s",
    )
    # untimed stops match the log's stretches of standing still, in order: as many as stops
    assert_failed(
        measured(client, upload(client, cell, PATH, STOPS, log, timed=False)),
        "stands still 2 times for the job's 3 stops",
    )
    # the same uncovered log by hash through the JSON API
    up = client.post(
        "/api/v1/blobs", params={"kind": "file"}, files=[("images", ("short.csv", log))]
    )
    assert up.status_code == 201, up.text
    images = []
    for k in STOPS:
        for c in sf.sphere_cell().cameras:
            name = f"{c.role}_{k}.png"
            blob = client.post(
                "/api/v1/blobs", files=[("images", (name, frame_png(k, c.role), "image/png"))]
            )
            assert blob.status_code == 201, blob.text
            sha = blob.json()[0]["sha256"]
            images.append(
                {
                    "sha256": sha,
                    "role": c.role,
                    "filename": name,
                    "group": k,
                    "timestamp_s": 10.0 * k,
                }
            )
    r = client.post(
        "/api/v1/jobs",
        json={
            "recipe_id": cell[PATH],
            "rig_id": cell["rig"],
            "inputs": [
                *images,
                {"kind": "robot_log", "sha256": up.json()[0]["sha256"], "filename": "short.csv"},
            ],
        },
    )
    assert_failed(measured(client, r), "does not cover 1 stop(s), the first at 20 s")
    assert counts(client) == stored | {"jobs": stored["jobs"] + 5}
    for job_id, job in before.items():
        assert client.get(f"/api/v1/jobs/{job_id}").json() == job
