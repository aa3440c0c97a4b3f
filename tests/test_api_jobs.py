"""The whole path over HTTP: image -> job -> worker process -> feature results -> verdict."""

import pytest
from fastapi.testclient import TestClient

from tests.conftest import (
    counts,
    create_recipe,
    create_rig,
    disk_png,
    upload_job,
    wait_for,
)


@pytest.fixture(scope="module")
def cell(client: TestClient) -> dict[str, int]:
    rig = create_rig(client, "cell-jobs")
    recipe = create_recipe(
        client,
        "hole-16",
        features=[
            {"name": "diameter", "nominal": 16.0, "lower_tol": -0.05, "upper_tol": 0.05},
            {"name": "centre_x", "nominal": 0.0, "lower_tol": -0.5, "upper_tol": 0.5},
        ],
    )
    return {"rig": rig, "recipe": recipe}


def results(job: dict) -> dict[str, dict]:
    return {r["name"]: r for r in job["results"]}


def test_uploaded_job_measures_the_true_diameter(client: TestClient, cell: dict) -> None:
    r = upload_job(
        client,
        cell["recipe"],
        cell["rig"],
        disk_png(16.02, (0.3, -0.7), seed=3),
        part_serial="SN-1",
        lot="L7",
        station="st-2",
        requester="mes",
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    f = results(job)
    assert abs(f["diameter"]["measured"] - 16.02) < 0.005
    assert abs(f["centre_x"]["measured"] - 0.3) < 0.005
    assert abs(f["centre_y"]["measured"] - (-0.7)) < 0.005
    assert f["diameter"]["deviation"] == pytest.approx(f["diameter"]["measured"] - 16.0)
    assert 0 < f["diameter"]["uncertainty"] < 0.005
    assert f["diameter"]["passed"] is True and f["diameter"]["decision"] == "conforms"
    assert f["centre_y"]["nominal"] is None  # measured, but not toleranced by the recipe
    assert job["verdict"] == "pass"
    assert (job["part_serial"], job["lot"], job["station"], job["requester"]) == (
        "SN-1",
        "L7",
        "st-2",
        "mes",
    )
    assert job["attempts"] == 1 and job["progress"] == 1.0
    assert set(job["stage_ms"]) == {"coarse", "edges", "fit", "uncertainty", "overlay"}
    overlay = client.get(job["artifacts"][0]["url"])
    assert overlay.status_code == 200 and overlay.content[:4] == b"\x89PNG"


def test_out_of_tolerance_part_fails(client: TestClient, cell: dict) -> None:
    r = upload_job(client, cell["recipe"], cell["rig"], disk_png(16.2, seed=4))
    job = wait_for(client, r.json()["id"])
    d = results(job)["diameter"]
    assert job["verdict"] == "fail"
    assert d["passed"] is False and d["decision"] == "does_not_conform"
    assert d["deviation"] == pytest.approx(0.2, abs=0.005)


def test_job_on_uploaded_blobs_by_hash(client: TestClient, cell: dict) -> None:
    image = disk_png(15.98, seed=5)
    up = client.post("/api/v1/blobs", files=[("images", ("a.png", image, "image/png"))])
    assert up.status_code == 201, up.text
    blob = up.json()[0]
    assert (blob["width"], blob["height"], blob["bit_depth"], blob["channels"]) == (640, 480, 8, 1)
    again = client.post("/api/v1/blobs", files=[("images", ("b.png", image, "image/png"))])
    assert again.json()[0]["sha256"] == blob["sha256"]  # stored once
    r = client.post(
        "/api/v1/jobs",
        json={
            "recipe_id": cell["recipe"],
            "rig_id": cell["rig"],
            "inputs": [{"sha256": blob["sha256"], "role": "c1", "filename": "a.png"}],
        },
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    assert abs(results(job)["diameter"]["measured"] - 15.98) < 0.005
    assert job["inputs"][0]["sha256"] == blob["sha256"]
    assert client.get(f"/api/v1/blobs/{blob['sha256']}").content == image
    # a job's inputs as read post back as a new job's, unchanged
    r = client.post(
        "/api/v1/jobs",
        json={"recipe_id": cell["recipe"], "rig_id": cell["rig"], "inputs": job["inputs"]},
    )
    assert r.status_code == 201, r.text
    copy = wait_for(client, r.json()["id"])
    assert copy["inputs"] == job["inputs"]
    assert results(copy)["diameter"]["measured"] == results(job)["diameter"]["measured"]
    # the former field names are still taken
    old = {"blob_sha256": blob["sha256"], "camera_role": "c1", "filename": "a.png"}
    r = client.post(
        "/api/v1/jobs",
        json={"recipe_id": cell["recipe"], "rig_id": cell["rig"], "inputs": [old]},
    )
    assert r.status_code == 201, r.text


def test_idempotency_key(client: TestClient, cell: dict) -> None:
    image = disk_png(16.0, seed=6)
    headers = {"Idempotency-Key": "mes-order-42"}
    first = upload_job(
        client, cell["recipe"], cell["rig"], image, headers=headers, part_serial="SN-42"
    )
    assert first.status_code == 201
    total = client.get("/api/v1/jobs").json()["total"]
    repeat = upload_job(
        client, cell["recipe"], cell["rig"], image, headers=headers, part_serial="SN-42"
    )
    assert repeat.status_code == 200 and repeat.json()["id"] == first.json()["id"]
    other = upload_job(
        client, cell["recipe"], cell["rig"], image, headers=headers, part_serial="SN-43"
    )
    assert other.status_code == 409
    assert other.json()["code"] == "idempotency_conflict"
    assert "mes-order-42" in other.json()["detail"]
    assert client.get("/api/v1/jobs").json()["total"] == total


def test_list_filters_and_paging(client: TestClient, cell: dict) -> None:
    ids = [
        upload_job(
            client, cell["recipe"], cell["rig"], disk_png(16.0, seed=10 + i), part_serial="LIST-1"
        ).json()["id"]
        for i in range(3)
    ]
    for i in ids:
        wait_for(client, i)
    page = client.get("/api/v1/jobs", params={"part_serial": "LIST-1", "limit": 2}).json()
    assert page["total"] == 3 and [j["id"] for j in page["items"]] == ids[::-1][:2]
    page2 = client.get(
        "/api/v1/jobs", params={"part_serial": "LIST-1", "limit": 2, "offset": 2}
    ).json()
    assert [j["id"] for j in page2["items"]] == [ids[0]]
    by_recipe = client.get(
        "/api/v1/jobs", params={"recipe": "hole-16", "status": "succeeded", "limit": 500}
    ).json()
    assert set(ids) <= {j["id"] for j in by_recipe["items"]}
    first = client.get(f"/api/v1/jobs/{ids[0]}").json()
    later = client.get(
        "/api/v1/jobs", params={"part_serial": "LIST-1", "created_after": first["created_at"]}
    ).json()
    assert later["total"] == 3
    none = client.get(
        "/api/v1/jobs", params={"part_serial": "LIST-1", "created_before": first["created_at"]}
    ).json()
    assert none["total"] == 0


def test_health_and_docs(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz").json()
    assert ready["ready"] is True and ready["checks"]["workers"]["workers"] == 2
    spec = client.get("/openapi.json").json()
    assert "/api/v1/jobs/upload" in spec["paths"]
    statuses = spec["components"]["schemas"]["JobOut"]["properties"]["status"]["enum"]
    assert set(statuses) == {"queued", "running", "succeeded", "failed", "cancelled"}
    docs = client.get("/docs").text
    assert "/static-offline-docs/swagger-ui-bundle.js" in docs  # no CDN: cells are offline
    assert client.get("/static-offline-docs/swagger-ui-bundle.js").status_code == 200
    assert "CellGauge" in client.get("/").text


def test_what_a_job_used_is_retired_the_rest_deleted(client: TestClient) -> None:
    rig = create_rig(client, "cell-retire")
    used = create_recipe(client, "retire-me")
    unused = create_recipe(client, "delete-me")
    job = upload_job(client, used, rig, disk_png(16.0, seed=9)).json()
    wait_for(client, job["id"])
    before = counts(client)
    r = client.delete(f"/api/v1/recipes/{used}")
    assert r.status_code == 409 and r.json()["code"] == "in_use", r.text
    assert "retire it instead" in r.json()["detail"]
    r = client.post(f"/api/v1/recipes/{used}/retire")
    assert r.status_code == 200 and r.json()["retired_at"] is not None
    listed = {x["id"] for x in client.get("/api/v1/recipes").json()}
    assert used not in listed
    assert used in {x["id"] for x in client.get("/api/v1/recipes?include_retired=true").json()}
    # refused for new work, kept for its job's history
    r = upload_job(client, used, rig, disk_png(16.0, seed=10))
    assert r.status_code == 422 and r.json()["code"] == "recipe_retired", r.text
    assert client.get(f"/api/v1/jobs/{job['id']}").json()["recipe_name"] == "retire-me"
    assert counts(client)["jobs"] == before["jobs"]  # the refused upload added no job
    assert client.post(f"/api/v1/recipes/{used}/restore").json()["retired_at"] is None
    assert client.delete(f"/api/v1/recipes/{unused}").status_code == 204
    assert client.get(f"/api/v1/recipes/{unused}").status_code == 404
    # a rig a job ran on is retired, not deleted; a new rig nothing used is deleted
    assert client.delete(f"/api/v1/rigs/{rig}").status_code == 409
    assert client.post(f"/api/v1/rigs/{rig}/retire").status_code == 200
    assert rig not in {x["id"] for x in client.get("/api/v1/rigs").json()}
    spare = create_rig(client, "cell-spare", calibrated=False)
    assert client.delete(f"/api/v1/rigs/{spare}").status_code == 204
    # a rig's active calibration is not deleted under it, even unused
    fresh = create_rig(client, "cell-fresh")
    cal = client.get("/api/v1/calibrations", params={"rig_id": fresh}).json()[0]
    assert cal["is_active"]
    r = client.delete(f"/api/v1/calibrations/{cal['id']}")
    assert r.status_code == 409 and "active calibration" in r.json()["detail"]
    # retired, it refuses new work
    retired = client.post(f"/api/v1/calibrations/{cal['id']}/retire").json()
    assert retired["retired_at"] is not None and retired["is_active"] is False
    r = client.post(f"/api/v1/calibrations/{cal['id']}/activate")
    assert r.status_code == 422 and r.json()["code"] == "calibration_retired"
