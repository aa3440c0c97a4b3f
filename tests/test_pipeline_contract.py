"""The pipeline contract (measurement.pipelines.base) end to end: a sequence-grouped pipeline
written against it (tests.support.pipelines.track_spot) runs over HTTP, its images decoded on
demand, its vector result keeping its covariance, its CSV stored as an artifact, its result
sections on the job."""

import csv
import io
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api.serializers import vector_out
from app.blobs import LocalBlobStore
from app.db.models import JobInput, VectorResult
from app.worker.measure import job_images
from measurement.errors import MeasurementError
from measurement.pipelines import base
from measurement.pipelines.base import (
    DataFile,
    MeasuredFeature,
    MeasuredVector,
    ResultSection,
)
from tests.conftest import create_recipe, png, wait_for
from tests.support import pipelines as test_pipelines

SPEED_PX_S = 50.0
STEP_S = 0.2


def spot_frame(x: float, y: float) -> np.ndarray:
    """A 640 x 480 frame with a bright 9 px disc at (x, y)."""
    yy, xx = np.mgrid[:480, :640]
    frame = np.full((480, 640), 20, np.uint8)
    frame[(xx - x) ** 2 + (yy - y) ** 2 <= 16] = 240
    return frame


def test_a_feature_is_a_value_or_a_reason() -> None:
    with pytest.raises(ValueError, match="value or why"):
        MeasuredFeature("d", None, "mm", None)
    with pytest.raises(ValueError, match="value or why"):
        MeasuredFeature("d", 1.0, "mm", None, not_measured="hidden")
    with pytest.raises(MeasurementError, match="no finite value"):
        MeasuredFeature("d", math.nan, "mm", 0.1)
    assert MeasuredFeature.missing("d", "mm", "hidden").not_measured == "hidden"


def test_a_vector_checks_its_shapes() -> None:
    with pytest.raises(ValueError, match="covariance must be 3x3"):
        MeasuredVector("p", ("x", "y", "z"), ("mm",) * 3, np.zeros(3), np.eye(2), "part")
    with pytest.raises(MeasurementError, match="non-finite"):
        MeasuredVector("p", ("x",), ("mm",), np.array([np.inf]), None, "part")
    with pytest.raises(ValueError, match="group for its key"):
        ResultSection("t", "T", "table", r"^station_\d+$")


def test_result_files_a_browser_would_run_are_refused() -> None:
    assert DataFile("track.csv", "text/csv", b"").media_type == "text/csv"
    xlsx = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"
    assert DataFile("report.xlsx", xlsx, b"").media_type == xlsx
    for media_type in ("text/html", "image/svg+xml", "application/xhtml+xml", "text/csv; x"):
        with pytest.raises(ValueError, match="media type"):
            DataFile("f.bin", media_type, b"")
    with pytest.raises(ValueError, match="name"):
        DataFile("../etc/passwd", "text/plain", b"")


def test_job_images_are_decoded_only_when_asked(tmp_path: Path) -> None:
    blobs = LocalBlobStore(tmp_path)
    good = blobs.put_bytes(png(spot_frame(100, 100)))
    rows = [
        JobInput(index=0, camera_role="c1", filename="a.png", group=0, blob_sha256=good),
        JobInput(index=1, camera_role="c1", filename="gone.png", group=1, blob_sha256="0" * 64),
    ]
    images = job_images(blobs, rows)  # the missing blob is not read yet
    assert [(i.name, i.group) for i in images] == [("a.png", 0), ("gone.png", 1)]
    assert images[0].pixels().shape == (480, 640)
    with pytest.raises(Exception):  # noqa: B017 - the read of the missing blob, now
        images[1].pixels()


def test_radians_reach_the_api_in_degrees() -> None:
    row = VectorResult(
        name="pose",
        frame="part",
        components=["x", "rx"],
        units=["mm", "rad"],
        values=[1.0, math.pi / 2],
        covariance=[[0.04, 0.0], [0.0, (math.pi / 180) ** 2]],
    )
    out = vector_out(row)
    assert out.units == ["mm", "deg"]
    assert out.values == pytest.approx([1.0, 90.0])
    assert out.uncertainties == pytest.approx([0.2, 1.0])


def test_installed_packages_add_pipelines_through_entry_points(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    plugin = base.Pipeline(
        name="plant_plugin",
        version="1",
        summary="a plant's own",
        params_type=test_pipelines.SpotParams,
        run=test_pipelines.track_spot,
        features={},
        features_of=lambda _p: {},
    )

    class Entry:
        def __init__(self, name: str, loaded: object) -> None:
            self.name, self.value, self._loaded = name, f"plant.{name}", loaded

        def load(self) -> object:
            if isinstance(self._loaded, Exception):
                raise self._loaded
            return self._loaded

    entries = [Entry("good", plugin), Entry("broken", ImportError("no module named plant"))]
    monkeypatch.setattr(base, "entry_points", lambda group: entries)
    with caplog.at_level(logging.ERROR):
        assert base.discover() == ["broken"]
    try:
        assert base.get_pipeline("plant_plugin") is plugin
        assert base.discover() == ["broken"]  # loading again registers nothing twice
        assert "broken" in caplog.text
    finally:
        del base._REGISTRY["plant_plugin"]


@pytest.fixture(scope="module")
def tracker(client: TestClient) -> dict[str, int]:
    r = client.post(
        "/api/v1/rigs",
        json={"name": "cell-track", "cameras": [{"role": "c1", "width": 640, "height": 480}]},
    )
    assert r.status_code == 201, r.text
    recipe = create_recipe(
        client,
        "spot-track",
        pipeline="test_spot_track",
        features=[{"name": "speed", "nominal": SPEED_PX_S, "lower_tol": -1, "upper_tol": 1}],
    )
    return {"rig": r.json()["id"], "recipe": recipe}


def test_a_sequence_pipeline_runs_end_to_end_over_http(
    client: TestClient, tracker: dict[str, int]
) -> None:
    n = 6
    xs = [100 + SPEED_PX_S * STEP_S * k for k in range(n)]
    files = [
        ("images", (f"t{k}.png", png(spot_frame(x, 200)), "image/png")) for k, x in enumerate(xs)
    ]
    r = client.post(
        "/api/v1/jobs/upload",
        data={
            "recipe_id": tracker["recipe"],
            "rig_id": tracker["rig"],
            "timestamps": [STEP_S * k for k in range(n)],
        },
        files=files,
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    # frames numbered in the order given, timestamps kept
    assert [(i["group"], i["timestamp_s"]) for i in job["inputs"]] == [
        (k, pytest.approx(STEP_S * k)) for k in range(n)
    ]
    got = {f["name"]: f for f in job["results"]}
    assert got["speed"]["measured"] == pytest.approx(SPEED_PX_S, abs=0.5)
    assert got["speed"]["passed"] is True and job["verdict"] == "pass"
    assert [got[f"frame_{k}.x_px"]["measured"] for k in range(n)] == pytest.approx(xs, abs=0.05)
    # the vector keeps its 2 x 2 covariance (the spot's spread over its pixel count)
    (start,) = job["vectors"]
    assert start["name"] == "spot.start" and start["components"] == ["x", "y"]
    assert start["values"] == pytest.approx([100, 200], abs=0.05)
    cov = np.array(start["covariance"])
    assert cov.shape == (2, 2) and np.allclose(cov, cov.T) and np.all(np.diag(cov) > 0)
    assert start["uncertainties"] == pytest.approx(np.sqrt(np.diag(cov)).tolist())
    # the trajectory, as the pipeline wrote it
    (traj,) = [a for a in job["artifacts"] if a["kind"] == "file"]
    assert (traj["name"], traj["media_type"]) == ("trajectory.csv", "text/csv")
    body = client.get(traj["url"])
    assert body.status_code == 200 and body.headers["content-type"].startswith("text/csv")
    blob = client.get(f"/api/v1/blobs/{traj['blob_sha256']}")  # a download, not a page
    assert blob.content == body.content and "attachment" in blob.headers["content-disposition"]
    assert blob.headers["x-content-type-options"] == "nosniff"
    rows = list(csv.DictReader(io.StringIO(body.text)))
    assert [float(row["x_px"]) for row in rows] == pytest.approx(xs, abs=0.05)
    # the page is told how to show it, without knowing the pipeline's name
    assert [s["id"] for s in job["sections"]] == ["frames", "start"]
    listed = {p["name"]: p for p in client.get("/api/v1/pipelines").json()}
    assert listed["test_spot_track"]["sections"] == job["sections"]
    assert listed["test_spot_track"]["needs"]["grouping"] == "sequence"


def test_a_sequence_without_timestamps_reports_speed_not_measured(
    client: TestClient, tracker: dict[str, int]
) -> None:
    files = [
        ("images", (f"t{k}.png", png(spot_frame(100 + 5 * k, 200)), "image/png")) for k in range(3)
    ]
    r = client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": tracker["recipe"], "rig_id": tracker["rig"]},
        files=files,
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    speed = {f["name"]: f for f in job["results"]}["speed"]
    assert speed["measured"] is None and speed["not_measured"] == "the images carry no timestamps"
    assert speed["passed"] is False and speed["decision"] == "not_measured"
    assert job["verdict"] == "fail"


def test_two_images_of_one_frame_are_refused(client: TestClient, tracker: dict[str, int]) -> None:
    frame = png(spot_frame(100, 200))
    r = client.post(
        "/api/v1/jobs/upload",
        data={"recipe_id": tracker["recipe"], "rig_id": tracker["rig"], "groups": [0, 0]},
        files=[("images", (f"t{k}.png", frame, "image/png")) for k in range(2)],
    )
    assert r.status_code == 422, r.text
    assert r.json()["code"] == "duplicate_frame_image" and "frame 0" in r.json()["detail"]
    r = client.post(
        "/api/v1/jobs/upload",
        data={
            "recipe_id": tracker["recipe"],
            "rig_id": tracker["rig"],
            "groups": [0, 1],
            "stations": [0, 1],
        },
        files=[("images", (f"t{k}.png", frame, "image/png")) for k in range(2)],
    )
    assert r.status_code == 422 and r.json()["code"] == "groups_twice"
