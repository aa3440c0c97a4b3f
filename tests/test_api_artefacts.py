"""Sphere artefacts over HTTP: created from their spheres or a CMM report, listed, read with
the check of their design at the tolerances asked for, written back as the CMM report they
came from; bad reports and values refused with the reason, nothing stored lost."""

import json

import pytest
from fastapi.testclient import TestClient

SPHERES = [
    {"id": "1", "x": 0.0, "y": 0.0, "z": 0.0, "diameter": 35.0},
    {"id": "2", "x": 225.0, "y": 0.0, "z": 0.0, "diameter": 40.0},
    {"id": "3", "x": 0.0, "y": 240.0, "z": 0.0, "diameter": 60.0},
    {"id": "4", "x": 255.0, "y": 270.0, "z": 30.0, "diameter": 35.0},
    {"id": "5", "x": 120.1, "y": 100.2, "z": 150.3, "diameter": 40.0},
]
CSV = (
    b"id,x,y,z,diameter,note\n"
    b"A,0,0,0,35.002,\n"
    b"B,225.013,0.004,0.001,40.001,\n"
    b"C,0.002,240.008,-0.003,59.998,tcp\n"
    b"D,255.1,270.2,30.3,35.0,\n"
)


def assert_error(r, status: int, code: str, *words: str) -> None:  # type: ignore[no-untyped-def]
    assert r.status_code == status, r.text
    body = r.json()
    assert body["code"] == code, body
    for w in words:
        assert w in body["detail"], body["detail"]


def upload(client: TestClient, name: str, content: bytes, filename: str = "cmm.csv"):  # type: ignore[no-untyped-def]
    return client.post(
        "/api/v1/artefacts/upload",
        data={"name": name, "description": "from the CMM"},
        files=[("file", (filename, content, "text/csv"))],
    )


@pytest.fixture(scope="module")
def made(client: TestClient) -> dict[str, dict]:
    r = client.post(
        "/api/v1/artefacts",
        json={
            "name": "robot-target",
            "description": "the end effector's coded target",
            "spheres": SPHERES,
        },
    )
    assert r.status_code == 201, r.text
    u = upload(client, "cmm-target", CSV)
    assert u.status_code == 201, u.text
    p = client.post("/api/v1/artefacts", json={"name": "flat", "spheres": SPHERES[:3]})
    assert p.status_code == 201, p.text
    return {"json": r.json(), "csv": u.json(), "planar": p.json()}


def test_created_from_spheres_with_its_design_check(made: dict) -> None:
    art = made["json"]
    assert (art["name"], art["description"]) == ("robot-target", "the end effector's coded target")
    assert art["spheres"] == SPHERES and art["created_at"]
    check = art["design_check"]
    # the tolerances a sphere_target recipe identifies with by default
    assert (check["length_tolerance_mm"], check["diameter_tolerance_mm"]) == (2.0, 2.5)
    assert check["ok"] is (check["warnings"] == [])
    assert check["distance_gap_mm"] > 0 and len(check["distance_pair"]) == 2
    assert all(len(pair) == 2 for pair in check["distance_pair"])
    assert check["mirror_margin_mm"] is not None  # not planar: sphere 5 is off the plane
    assert check["diameter_gap_mm"] == pytest.approx(5.0)


def test_created_from_a_cmm_report(made: dict) -> None:
    art = made["csv"]
    assert [s["id"] for s in art["spheres"]] == ["A", "B", "C", "D"]
    assert art["spheres"][1] == {
        "id": "B",
        "x": 225.013,
        "y": 0.004,
        "z": 0.001,
        "diameter": 40.001,
    }
    assert art["design_check"]["mirror_margin_mm"] > 1  # D stands 30 mm off A, B, C's plane


def test_margins_without_a_bound_are_null(made: dict) -> None:
    """Three spheres of three diameter classes on a plane: no relabelling is compatible, and
    the mirror image is the artefact turned over."""
    check = made["planar"]["design_check"]
    assert (check["triangle_margin_mm"], check["triangle_pair"]) == (None, None)
    assert check["mirror_margin_mm"] is None and check["ok"] is True


def test_listed_and_read_with_the_tolerances_asked_for(client: TestClient, made: dict) -> None:
    listed = client.get("/api/v1/artefacts").json()
    assert [a["name"] for a in listed] == ["robot-target", "cmm-target", "flat"]
    assert listed[0]["spheres"] == SPHERES
    one = client.get(f"/api/v1/artefacts/{made['json']['id']}").json()
    assert one == made["json"]
    loose = client.get(
        f"/api/v1/artefacts/{made['json']['id']}",
        params={"length_tolerance_mm": 40, "diameter_tolerance_mm": 3},
    ).json()["design_check"]
    assert loose["length_tolerance_mm"] == 40 and loose["ok"] is False
    assert any("length tolerance is 40 mm" in w for w in loose["warnings"]), loose["warnings"]
    assert client.get("/api/v1/artefacts/9999").status_code == 404
    # a tolerance that would make the check compare every pair of triples is refused
    huge = {"length_tolerance_mm": 1000}
    assert client.get(f"/api/v1/artefacts/{made['json']['id']}", params=huge).status_code == 422


def test_the_cmm_report_round_trips(client: TestClient, made: dict) -> None:
    for art in made.values():
        r = client.get(f"/api/v1/artefacts/{art['id']}/cmm.csv")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
        assert "attachment" in r.headers["content-disposition"]
        again = upload(client, f"{art['name']}-again", r.content)
        assert again.status_code == 201, again.text
        assert again.json()["spheres"] == art["spheres"]


def test_refusals_say_why_and_lose_nothing(client: TestClient, made: dict) -> None:
    before = client.get("/api/v1/artefacts").json()
    r = client.post("/api/v1/artefacts", json={"name": "robot-target", "spheres": SPHERES})
    assert_error(r, 409, "artefact_exists", "robot-target")
    assert_error(upload(client, "cmm-target", CSV), 409, "artefact_exists", "cmm-target")
    r = upload(client, "garbage", b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01\x00", "photo.jpg")
    assert_error(r, 422, "invalid_cmm_csv", "photo.jpg", "not UTF-8")
    r = upload(client, "no-diameter", b"id,x,y,z\nA,0,0,0\nB,1,0,0\nC,0,1,0\n")
    assert_error(r, 422, "invalid_cmm_csv", "lacks column(s) diameter")
    r = upload(client, "nan", CSV.replace(b"255.1", b"nan"))
    assert_error(r, 422, "invalid_cmm_csv", "line 5", "not a finite number")
    r = upload(client, "huge", CSV + b"E,1,2,3,4\n" * 120_000)
    assert_error(r, 422, "invalid_cmm_csv", "1 MB")
    nan = [SPHERES[0] | {"x": float("nan")}, *SPHERES[1:]]
    r = client.post(  # JSON's NaN extension, as Python writes it
        "/api/v1/artefacts",
        content=json.dumps({"name": "nan", "spheres": nan}),
        headers={"content-type": "application/json"},
    )
    assert_error(r, 422, "validation_error", "spheres.0.x")
    overlapping = [SPHERES[0], SPHERES[1], SPHERES[2] | {"x": 10.0, "y": 0.0}]
    r = client.post("/api/v1/artefacts", json={"name": "overlap", "spheres": overlapping})
    assert_error(r, 422, "invalid_artefact", "'1' and '3' overlap")
    r = client.post("/api/v1/artefacts", json={"name": "two", "spheres": SPHERES[:2]})
    assert_error(r, 422, "validation_error", "spheres")
    url = f"/api/v1/artefacts/{made['json']['id']}"
    for bad in ("0", "-1", "inf", "nan", "wide"):
        r = client.get(url, params={"length_tolerance_mm": bad})
        assert_error(r, 422, "validation_error", "length_tolerance_mm")
    assert client.get("/api/v1/artefacts").json() == before
