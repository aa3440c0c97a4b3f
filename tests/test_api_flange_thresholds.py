"""POST /pipelines/flange_pose/propose-thresholds: a flange recipe's ring colour from a point
or box marked on one image, checked by the pipeline's ring finder; the mistakes a person
makes answered 4xx with what to do, nothing stored."""

import base64
import hashlib

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.services import target_check
from measurement.flange.segment import HsvRange
from tests.conftest import png, sqlite_only
from tests.support.ring_frames import CENTRE, INNER, ON_RING, OUTER, RING_AREA, TURN, ring_frame

client = pytest.fixture(scope="module", name="client")(sqlite_only)

URL = "/api/v1/pipelines/flange_pose/propose-thresholds"


def annulus(grow_px: int) -> np.ndarray:
    """(480, 640) bool: the ring, its outer ellipse grown and its inner shrunk by grow_px."""
    ring = np.zeros((480, 640), np.uint8)
    cv2.ellipse(ring, CENTRE, (OUTER[0] + grow_px, OUTER[1] + grow_px), TURN, 0, 360, 255, -1)
    cv2.ellipse(ring, CENTRE, (INNER[0] - grow_px, INNER[1] - grow_px), TURN, 0, 360, 0, -1)
    return ring > 0


def propose(client: TestClient, image: bytes, **mark: object):  # type: ignore[no-untyped-def]
    return client.post(URL, files={"image": ("flange.png", image)}, data=mark)


def decoded(data_url: str) -> np.ndarray:
    assert data_url.startswith("data:image/png;base64,")
    raw = np.frombuffer(base64.b64decode(data_url.split(",", 1)[1]), np.uint8)
    return cv2.imdecode(raw, cv2.IMREAD_COLOR)


def test_a_point_on_the_ring_gives_thresholds_that_select_it(client: TestClient) -> None:
    frame = ring_frame()
    image = png(frame)
    r = propose(client, image, x=ON_RING[0], y=ON_RING[1])
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["ring_found"] and got["ring_problem"] is None
    # the mask is the ring: its area, all of it the component marked
    assert got["mask_area_px"] == got["marked_area_px"]
    assert abs(got["mask_area_px"] - RING_AREA) < 0.03 * RING_AREA
    mask = HsvRange(tuple(got["hsv_lower"]), tuple(got["hsv_upper"])).mask(frame) > 0
    assert mask[annulus(-3)].mean() > 0.99 and not mask[~annulus(3)].any()  # 3 px off its edges
    assert decoded(got["preview"]).shape == frame.shape
    # ready to paste into a flange_pose recipe
    r = client.post(
        "/api/v1/recipes",
        json={
            "name": "flange",
            "pipeline": "flange_pose",
            "params": {"hsv_lower": got["hsv_lower"], "hsv_upper": got["hsv_upper"]},
        },
    )
    assert r.status_code == 201, r.text
    assert not client.app.state.ctx.blobs.exists(hashlib.sha256(image).hexdigest())


def test_a_box_on_a_large_frame_and_a_preview_bounded_to_1280_px(client: TestClient) -> None:
    """And a 16-bit frame with an alpha channel: its colour is what counts."""
    frame = cv2.resize(ring_frame(), None, fx=3, fy=3, interpolation=cv2.INTER_LINEAR)
    deep = np.dstack([frame, np.full(frame.shape[:2], 255, np.uint8)]).astype(np.uint16) * 257
    x, y = 3 * ON_RING[0], 3 * ON_RING[1]
    r = propose(client, png(deep), box=f"{x - 20},{y - 20},{x + 20},{y + 20}")
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["ring_found"] and got["mask_area_px"] == got["marked_area_px"]
    assert decoded(got["preview"]).shape == (960, 1280, 3)


def test_a_disk_of_the_ring_colour_is_no_ring(client: TestClient) -> None:
    r = propose(client, png(ring_frame(solid=True)), x=CENTRE[0], y=CENTRE[1])
    assert r.status_code == 200, r.text
    got = r.json()
    assert not got["ring_found"] and "not an annulus" in got["ring_problem"]
    assert got["preview"].startswith("data:image/png;base64,")


def test_mistakes_are_answered_with_what_to_do(client: TestClient) -> None:
    image = png(ring_frame())
    on = {"x": ON_RING[0], "y": ON_RING[1]}
    cases = [
        (propose(client, b"not an image", **on), "invalid_image", "flange.png"),
        (propose(client, image[:3000], **on), "invalid_image", "flange.png"),  # truncated
        (propose(client, png(ring_frame()[..., 0]), **on), "not_colour", "colour capture"),
        (propose(client, image), "no_mark", "give x and y"),
        (propose(client, image, x=3), "no_mark", "give x and y"),
        (propose(client, image, box="1,2,30,40", **on), "no_mark", "not both"),
        (propose(client, image, box="1,2,3"), "invalid_box", "x0,y0,x1,y1"),
        (propose(client, image, x=640, y=10), "outside_image", "640x480"),
        (propose(client, image, box="-5,0,10,10"), "outside_image", "640x480"),
        (propose(client, image, x=20, y=20), "unusable_mark", "grey"),  # the wall
        (propose(client, image, x="left", y=3), "validation_error", "x"),
    ]
    for r, code, words in cases:
        assert r.status_code == 422 and r.json()["code"] == code, (code, r.text)
        assert words in r.json()["detail"], (code, r.json()["detail"])


def test_proposals_share_the_detection_slots(client: TestClient) -> None:
    slots = target_check.CHECKS_AT_ONCE  # in the web process, as the target checks: two at once
    assert slots.acquire(blocking=False) and slots.acquire(blocking=False)
    try:
        r = propose(client, png(ring_frame()), x=ON_RING[0], y=ON_RING[1])
        assert r.status_code == 429 and r.json()["code"] == "busy"
    finally:
        slots.release()
        slots.release()
