"""Files a pipeline takes besides its images (a robot's TCP log) over HTTP: uploaded with the
job or by hash, checked by the pipeline's file slot before the job exists, read by the
pipeline in the worker, listed on the job; refusals store nothing."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from alembic import command
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, inspect, text

from app.blobs import LocalBlobStore
from app.db.migrate import alembic_config, upgrade
from app.db.models import JobInput
from app.worker.measure import job_files
from measurement.pipelines.base import FileSlot, InputFile, Needs
from tests.conftest import counts, create_recipe, create_rig, disk_png, postgres_database, wait_for

LOG = b"t,x,y,z\n0,0,0,0\n1,3,4,0\n2,3,4,12\n"  # 3 poses, a path of 5 + 12 mm


@pytest.fixture(scope="module")
def cell(client: TestClient) -> dict[str, int]:
    return {
        "rig": create_rig(client, "cell-files", calibrated=False),
        "recipe": create_recipe(client, "robot-path", pipeline="test_robot_log", features=[]),
        "plain": create_recipe(
            client, "sleepy-files", pipeline="test_sleepy", params={"seconds": 0}, features=[]
        ),
    }


def upload(
    client: TestClient,
    recipe: int,
    rig: int,
    files: list[tuple[str, bytes]],
    kinds: list[str] | None = None,
    headers: dict[str, str] | None = None,
):  # type: ignore[no-untyped-def]
    """A job with one image and ``files`` (name, bytes), robot logs unless ``kinds`` says."""
    return client.post(
        "/api/v1/jobs/upload",
        data={
            "recipe_id": recipe,
            "rig_id": rig,
            "file_kinds": kinds if kinds is not None else ["robot_log"] * len(files),
        },
        files=[("images", ("part.png", disk_png(16.0), "image/png"))]
        + [("files", (name, content, "text/csv")) for name, content in files],
        headers=headers or {},
    )


def assert_error(r, status: int, code: str, *words: str) -> None:  # type: ignore[no-untyped-def]
    assert r.status_code == status, r.text
    body = r.json()
    assert body["code"] == code, body
    for w in words:
        assert w in body["detail"], body["detail"]


def results(job: dict) -> dict[str, dict]:
    return {r["name"]: r for r in job["results"]}


def test_a_slot_names_its_kind_once() -> None:
    with pytest.raises(ValueError, match="lower-case"):
        FileSlot("Robot log", "a log")
    with pytest.raises(ValueError, match="not 'image'"):
        FileSlot("image", "a picture")
    with pytest.raises(ValueError, match="unique"):
        Needs(files=(FileSlot("robot_log", "a"), FileSlot("robot_log", "b")))
    assert InputFile.of("robot_log", "a.csv", b"x").content() == b"x"


def test_job_files_are_read_only_when_asked(tmp_path: Path) -> None:
    blobs = LocalBlobStore(tmp_path)
    sha = blobs.put_bytes(LOG)
    rows = [
        JobInput(index=1, kind="robot_log", camera_role="", filename="a.csv", blob_sha256=sha),
        JobInput(index=2, kind="other", camera_role="", filename="gone", blob_sha256="0" * 64),
    ]
    files = job_files(blobs, rows)  # the missing blob is not read yet
    assert [(f.kind, f.name) for f in files] == [("robot_log", "a.csv"), ("other", "gone")]
    assert files[0].content() == LOG
    with pytest.raises(FileNotFoundError):
        files[1].content()


def test_pipelines_list_the_files_they_take(client: TestClient) -> None:
    pipelines = {p["name"]: p for p in client.get("/api/v1/pipelines").json()}
    assert pipelines["test_robot_log"]["needs"]["files"] == [
        {
            "kind": "robot_log",
            "description": "The robot's TCP log (CSV: t,x,y,z)",
            "max_bytes": 10_000,
        }
    ]
    assert pipelines["circle_gauge"]["needs"]["files"] == []


def test_a_robot_log_reaches_the_pipeline_and_the_job_lists_it(
    client: TestClient, cell: dict
) -> None:
    r = upload(client, cell["recipe"], cell["rig"], [("tcp.csv", LOG)])
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    f = results(job)
    assert f["log_rows"]["measured"] == 3 and f["log_rows"]["details"] == {"file": "tcp.csv"}
    assert f["path_mm"]["measured"] == pytest.approx(17.0)
    image, log = job["inputs"]
    assert (image["kind"], image["role"], image["index"]) == ("image", "c1", 0)
    assert (log["kind"], log["role"], log["filename"], log["index"]) == (
        "robot_log",
        "",
        "tcp.csv",
        1,
    )
    assert (log["group"], log["timestamp_s"]) == (None, None)
    assert client.get(f"/api/v1/blobs/{log['sha256']}").content == LOG
    # a job's inputs as read post back as a new job's, its file with them
    r = client.post(
        "/api/v1/jobs",
        json={"recipe_id": cell["recipe"], "rig_id": cell["rig"], "inputs": job["inputs"]},
    )
    assert r.status_code == 201, r.text
    copy = wait_for(client, r.json()["id"])
    assert copy["inputs"] == job["inputs"]
    assert results(copy)["path_mm"]["measured"] == pytest.approx(17.0)


def test_a_job_may_leave_its_file_out(client: TestClient, cell: dict) -> None:
    r = upload(client, cell["recipe"], cell["rig"], [])
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    assert results(job)["log_rows"]["not_measured"] == "the job has no robot log"
    assert [i["kind"] for i in job["inputs"]] == ["image"]


def test_a_file_by_hash_through_the_json_api(client: TestClient, cell: dict) -> None:
    up = client.post(
        "/api/v1/blobs", params={"kind": "file"}, files=[("images", ("tcp.csv", LOG, "text/csv"))]
    )
    assert up.status_code == 201, up.text
    blob = up.json()[0]
    assert (blob["media_type"], blob["width"], blob["size"]) == (
        "application/octet-stream",
        None,
        len(LOG),
    )
    image = client.post(
        "/api/v1/blobs", files=[("images", ("part.png", disk_png(16.0), "image/png"))]
    ).json()[0]
    body = {
        "recipe_id": cell["recipe"],
        "rig_id": cell["rig"],
        "inputs": [
            {"sha256": image["sha256"], "role": "c1", "filename": "part.png"},
            {"sha256": blob["sha256"], "kind": "robot_log", "filename": "tcp.csv"},
        ],
    }
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert results(job)["log_rows"]["measured"] == 3
    # a file where an image belongs, an unknown hash, a role on a file, an image without one
    as_image = {"sha256": blob["sha256"], "role": "c1", "filename": "tcp.csv"}
    r = client.post("/api/v1/jobs", json=body | {"inputs": [as_image]})
    assert_error(r, 422, "not_an_image", "tcp.csv", "not stored as an image")
    unknown = {"sha256": "0" * 64, "kind": "robot_log", "filename": "lost.csv"}
    r = client.post("/api/v1/jobs", json=body | {"inputs": [body["inputs"][0], unknown]})
    assert_error(r, 422, "file_missing", "lost.csv", "kind=file")
    with_role = {"sha256": blob["sha256"], "kind": "robot_log", "role": "c1"}
    r = client.post("/api/v1/jobs", json=body | {"inputs": [body["inputs"][0], with_role]})
    assert_error(r, 422, "validation_error", "no camera role")
    r = client.post("/api/v1/jobs", json=body | {"inputs": [{"sha256": image["sha256"]}]})
    assert_error(r, 422, "validation_error", "needs its camera role")


def test_an_image_stored_as_a_file_first_is_an_image_when_uploaded_as_one(
    client: TestClient,
) -> None:
    picture = disk_png(15.0, seed=9)
    client.post("/api/v1/blobs", params={"kind": "file"}, files=[("images", ("p.png", picture))])
    again = client.post("/api/v1/blobs", files=[("images", ("p.png", picture, "image/png"))])
    assert again.status_code == 201, again.text
    meta = client.get(f"/api/v1/blobs/{again.json()[0]['sha256']}/meta").json()
    assert (meta["media_type"], meta["width"], meta["height"]) == ("image/png", 640, 480)


def test_files_in_the_idempotency_key(client: TestClient, cell: dict) -> None:
    headers = {"Idempotency-Key": "path-job-7"}
    first = upload(client, cell["recipe"], cell["rig"], [("tcp.csv", LOG)], headers=headers)
    assert first.status_code == 201, first.text
    again = upload(client, cell["recipe"], cell["rig"], [("tcp.csv", LOG)], headers=headers)
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    other = LOG + b"3,3,4,13\n"
    r = upload(client, cell["recipe"], cell["rig"], [("tcp.csv", other)], headers=headers)
    assert_error(r, 409, "idempotency_conflict")
    wait_for(client, first.json()["id"])


def test_refused_files_say_why_and_store_nothing(client: TestClient, cell: dict) -> None:
    r = upload(client, cell["recipe"], cell["rig"], [("tcp.csv", LOG)])
    kept = wait_for(client, r.json()["id"])
    before = counts(client)
    rig, recipe = cell["rig"], cell["recipe"]
    r = upload(client, recipe, rig, [("tcp.csv", LOG)], kinds=["pose_log"])
    assert_error(r, 422, "file_kind_unknown", "pose_log", "files it takes: robot_log")
    r = upload(client, recipe, rig, [("tcp.csv", b"a,b\n1,2\n")])
    assert_error(r, 422, "file_refused", "tcp.csv", "first line must be the header t,x,y,z")
    r = upload(client, recipe, rig, [("tcp.csv", b"t,x,y,z\n0,0,0,0\n1,2,x\n")])
    assert_error(r, 422, "file_refused", "line 3")
    r = upload(client, recipe, rig, [("tcp.csv", b"\xff\xfe\x00garbage")])
    assert_error(r, 422, "file_refused", "not UTF-8")
    r = upload(client, recipe, rig, [("a.csv", LOG), ("b.csv", LOG)])
    assert_error(r, 422, "file_kind_twice", "robot_log")
    r = upload(client, recipe, rig, [("tcp.csv", LOG)], kinds=[])
    assert_error(r, 422, "file_kinds_mismatch", "one kind per file")
    r = upload(client, recipe, rig, [("big.csv", LOG + b"0,0,0,0\n" * 2000)])
    assert_error(r, 422, "file_too_large", "big.csv", "10000")
    r = upload(client, cell["plain"], rig, [("tcp.csv", LOG)])
    assert_error(r, 422, "file_kind_unknown", "takes no such file", "it takes no files")
    assert counts(client) == before
    assert client.get(f"/api/v1/jobs/{kept['id']}").json() == kept


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'm.db'}"
    else:
        yield from postgres_database()


def test_downgrade_keeps_a_file_input_as_an_input_of_its_kind(database_url: str) -> None:
    """Before 0009 every input is an image with a camera role: a file keeps its row, its
    kind as its role, so the older code still lists it."""
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.begin() as c:
        c.execute(
            text(
                "INSERT INTO rigs (name, description, created_at) "
                "VALUES ('r', '', CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                "INSERT INTO jobs (kind, rig_id, status, progress, stage, attempts, "
                "cancel_requested, requester, webhook_attempts, created_at) VALUES "
                "('measurement', 1, 'succeeded', 1.0, 'done', 1, false, '', 0, CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                "INSERT INTO blobs (sha256, size, media_type, created_at) VALUES "
                "('ab', 1, 'image/png', CURRENT_TIMESTAMP), "
                "('cd', 1, 'application/octet-stream', CURRENT_TIMESTAMP)"
            )
        )
        c.execute(
            text(
                'INSERT INTO job_inputs (job_id, "index", camera_role, filename, blob_sha256) '
                "VALUES (1, 0, 'c1', 'a.png', 'ab')"
            )
        )
        c.execute(
            text(
                'INSERT INTO job_inputs (job_id, "index", kind, camera_role, filename, '
                "blob_sha256) VALUES (1, 1, 'robot_log', '', 'tcp.csv', 'cd')"
            )
        )
        c.execute(
            text(
                "INSERT INTO artefacts (name, description, spheres, created_at) "
                "VALUES ('a', '', '[]', CURRENT_TIMESTAMP)"
            )
        )
        assert c.execute(text("SELECT kind FROM job_inputs ORDER BY id")).scalars().all() == [
            "image",
            "robot_log",
        ]
    command.downgrade(alembic_config(database_url), "0008")
    with engine.connect() as c:
        rows = c.execute(text("SELECT camera_role, filename FROM job_inputs ORDER BY id")).all()
        assert [tuple(r) for r in rows] == [("c1", "a.png"), ("robot_log", "tcp.csv")]
        assert "artefacts" not in inspect(c).get_table_names()
    upgrade(database_url)
    engine.dispose()
