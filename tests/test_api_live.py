"""What the dashboard reads besides the CRUD routes: job events (SSE), trends with process
capability, and the 3D view of a planar_gauge job behind the app's port."""

import json
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import pytest
import viser
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.gauge_cell import BLOCK, FEATURES, block_frames, gauge_cell, png
from app.main import create_app
from app.services.trends import TrendPoint, capability
from app.viewer.routes import PROTOCOL
from app.viewer.scene_codec import decode_scene
from tests.conftest import (
    create_recipe,
    create_rig,
    disk_png,
    import_calibration,
    make_settings,
    upload_job,
    wait_for,
)


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(tmp_path_factory.mktemp("live")))) as c:
        yield c


def events(client: TestClient, **params: object) -> list[tuple[str, dict]]:
    """The (event, data) pairs of one stream, read until it ends."""
    out, event = [], None
    with client.stream("GET", "/api/v1/jobs/events", params=params) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: "):
                out.append((event, json.loads(line[6:])))
                if event == "end":
                    break
    return out


def test_one_job_stream_reports_progress_then_ends(client: TestClient) -> None:
    rig = create_rig(client, "sse", calibrated=False)
    recipe = create_recipe(
        client, "slow", "test_sleepy", params={"seconds": 1.0, "steps": 5}, features=[]
    )
    job = upload_job(client, recipe, rig, disk_png(16.0)).json()
    got = events(client, job_id=job["id"])
    jobs = [data for kind, data in got if kind == "job"]
    assert got[-1][0] == "end"
    assert jobs[-1]["status"] == "succeeded" and jobs[-1]["progress"] == 1.0
    assert any(j["status"] == "running" and 0 < j["progress"] < 1 for j in jobs)
    states = [(j["status"], j["progress"], j["stage"]) for j in jobs]
    assert len(states) == len(set(states))  # only changes are sent
    again = events(client, job_id=job["id"])  # an ended job: its state, then the end
    assert [kind for kind, _ in again] == ["job", "end"] and again[0][1]["status"] == "succeeded"
    r = client.get("/api/v1/jobs/events", params={"job_id": 10_000})
    assert r.status_code == 404 and r.json()["code"] == "job_not_found"


def test_list_stream_reports_active_jobs_and_their_end(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.api.routes import events as route

    monkeypatch.setattr(route, "STREAM_S", 2.5)  # the stream closes by itself
    rig = create_rig(client, "sse-list", calibrated=False)
    recipe = create_recipe(client, "slow-list", "test_sleepy", params={"seconds": 1.0}, features=[])
    job = upload_job(client, recipe, rig, disk_png(16.0)).json()
    seen = [data for kind, data in events(client) if data.get("id") == job["id"]]
    assert seen and seen[0]["status"] in ("queued", "running")
    assert seen[-1]["status"] == "succeeded"
    assert "results" not in seen[-1]  # summaries, as in GET /jobs


def test_capability_of_a_window() -> None:
    t0 = datetime(2026, 1, 1, tzinfo=UTC)

    def point(k: int, value: float | None) -> TrendPoint:
        return TrendPoint(k, None, t0 + timedelta(hours=k), 1, value, 0.001, 10.0, -0.1, 0.1, True)

    cap = capability([point(k, v) for k, v in enumerate([10.0, 10.02, 9.98, None])])
    assert cap.n == 3 and cap.not_measured == 1
    assert cap.mean == pytest.approx(10.0) and cap.sigma == pytest.approx(0.02)
    assert (cap.lsl, cap.usl) == pytest.approx((9.9, 10.1))
    assert cap.cp == pytest.approx(0.2 / (6 * 0.02))
    assert cap.cpk == pytest.approx(0.1 / (3 * 0.02))
    one = capability([point(0, 10.0)])
    assert one.sigma is None and one.cp is None and one.cpk is None


@pytest.fixture(scope="module")
def planar_job(client: TestClient) -> dict:
    """A gauge-block job on the demo cell (quarter scale): its scene is stored."""

    cell = gauge_cell()
    rig = client.post("/api/v1/rigs", json=cell.rig_body("gauge")).json()["id"]
    import_calibration(client, rig, cell.calibration(), "reference_plane")
    recipe = create_recipe(client, "block", "planar_gauge", cell.recipe_params(), list(FEATURES))
    frame = block_frames(cell, BLOCK, [1])[0]
    job = upload_job(client, recipe, rig, png(frame), part_serial="GB-T1").json()
    return wait_for(client, job["id"])


def test_trend_of_a_feature(client: TestClient, planar_job: dict) -> None:
    r = client.get("/api/v1/trends", params={"recipe": "block", "feature": "length"})
    assert r.status_code == 200, r.text
    t = r.json()
    assert t["unit"] == "mm" and len(t["points"]) == 1
    p = t["points"][0]
    assert p["job_id"] == planar_job["id"] and p["part_serial"] == "GB-T1"
    assert abs(p["measured"] - 60.0) < 0.01 and (p["nominal"], p["upper_tol"]) == (60.0, 0.05)
    assert t["capability"]["n"] == 1 and t["capability"]["sigma"] is None
    empty = client.get("/api/v1/trends", params={"recipe": "block", "feature": "nothing"}).json()
    assert empty["points"] == [] and empty["unit"] is None


def test_scene_artifacts_and_the_proxied_3d_view(client: TestClient, planar_job: dict) -> None:
    job = planar_job
    assert job["status"] == "succeeded", job["error"]
    kinds = {a["kind"]: a for a in job["artifacts"]}
    scene = decode_scene(client.get(kinds["scene"]["url"]).content)
    assert scene.frame == "reference plane"
    assert {p.name for p in scene.points} == {"left", "right", "side"}
    snapshot = client.get(f"/viewer/{job['id']}/snapshot.html")
    assert snapshot.status_code == 200 and snapshot.text.count("__VISER_EMBED_DATA__") == 1
    assert "attachment" in snapshot.headers["content-disposition"]
    kept = client.get(f"/api/v1/jobs/{job['id']}").json()["artifacts"]
    (page,) = [a for a in kept if a["kind"] == "scene_snapshot"]  # built once, then kept
    assert client.get(f"/viewer/{job['id']}/snapshot.html").content == snapshot.content
    assert client.get(page["url"]).content == snapshot.content

    page = client.get(f"/viewer/{job['id']}/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    with client.websocket_connect(f"/viewer/{job['id']}", subprotocols=[PROTOCOL]) as ws:
        assert ws.accepted_subprotocol == PROTOCOL
        assert len(ws.receive_bytes()) > 0  # viser's scene messages, relayed
        viewer = client.app.state.viewers.get(job["id"])
        assert viewer is not None and viewer.viewers == 1
        node = viewer.server.scene.get_handle_by_name
        assert node(f"/job/{job['id']}/curves/left") is not None
        assert node(f"/job/{job['id']}/cameras/c1/frustum") is not None
        assert "length = 60.00" in node(f"/job/{job['id']}/labels/length").text
    with (
        pytest.raises(WebSocketDisconnect) as refused,
        client.websocket_connect(f"/viewer/{job['id']}", subprotocols=["viser-v0.0.1"]) as ws,
    ):
        ws.receive_bytes()
    assert refused.value.code == 1002


def test_a_job_without_scene_has_no_3d_view(client: TestClient) -> None:
    rig = create_rig(client, "flat", calibrated=False)
    recipe = create_recipe(client, "flat", "test_sleepy", params={"seconds": 0.0}, features=[])
    job = wait_for(client, upload_job(client, recipe, rig, disk_png(16.0)).json()["id"])
    r = client.get(f"/viewer/{job['id']}/")
    assert r.status_code == 409 and r.json()["code"] == "no_scene"
    assert client.get("/viewer/99999/").status_code == 404
    with (
        pytest.raises(WebSocketDisconnect) as refused,
        client.websocket_connect(
            f"/viewer/{job['id']}", subprotocols=[f"viser-v{viser.__version__}"]
        ) as ws,
    ):
        ws.receive_bytes()
    assert refused.value.code == 1011
