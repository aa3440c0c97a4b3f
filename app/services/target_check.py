"""Checking one capture before calibrating: is the target found in it, and where."""

import base64
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, BinaryIO

import cv2
import numpy as np

from app.blobs import BlobStore
from app.errors import Busy
from app.images import load_pixels
from app.services.calibrations import target_spec
from app.services.uploads import staged_image
from app.settings import Settings
from measurement.calibration.detect import TargetRejected, detect_target
from measurement.errors import MeasurementError
from measurement.images import to_display_bgr, to_grey

OVERLAY_SIDE_PX = 1280
# A check runs in the web process, not on a worker: small images only, two at a time (a
# board search on a large textured frame can take tens of seconds).
CHECK_MAX_PIXELS = 25_000_000
CHECKS_AT_ONCE = threading.BoundedSemaphore(2)


@contextmanager
def detection_slot() -> Iterator[None]:
    """One of the CHECKS_AT_ONCE slots for detection in the web process, or 429 ``busy``."""
    if not CHECKS_AT_ONCE.acquire(blocking=False):
        raise Busy("two captures are being checked already: try again in a moment", "busy")
    try:
        yield
    finally:
        CHECKS_AT_ONCE.release()


@dataclass(frozen=True, eq=False)
class TargetCheck:
    """found: the target's points (N, 2) px in the target's order, or None with the reason
    (a TargetRejected reason) and detail; overlay_png: the image with the points drawn."""

    points: np.ndarray | None
    sharpness: float | None
    reason: str | None
    detail: str | None
    overlay_png: bytes


def check_target(
    blobs: BlobStore, settings: Settings, source: BinaryIO, filename: str, target: dict[str, Any]
) -> TargetCheck:
    """Detect ``target`` in one uploaded image, as a calibration would; nothing is stored."""
    spec = target_spec(target)
    with detection_slot():
        with staged_image(blobs, settings, source, filename, CHECK_MAX_PIXELS) as staged:
            pixels = load_pixels(staged[2])
        try:
            found = detect_target(pixels, spec)
        except TargetRejected as exc:
            return TargetCheck(None, None, exc.reason, str(exc), _overlay(pixels, None))
        except MeasurementError as exc:  # a detection that cannot be refined
            return TargetCheck(None, None, "not_found", str(exc), _overlay(pixels, None))
        return TargetCheck(
            found.points, found.sharpness, None, None, _overlay(pixels, found.points)
        )


def _overlay(pixels: np.ndarray, points: np.ndarray | None) -> bytes:
    """The image (its longer side reduced to OVERLAY_SIDE_PX) with the points: the first
    one ringed, the order shown by a line through them."""
    grey = to_grey(pixels)
    if grey.dtype != np.uint8:
        grey = cv2.normalize(grey, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    scale = min(1.0, OVERLAY_SIDE_PX / max(grey.shape))
    canvas = to_display_bgr(cv2.resize(grey, None, fx=scale, fy=scale) if scale < 1 else grey)
    if points is not None:
        pts = np.round(points * scale).astype(np.int32)
        cv2.polylines(canvas, [pts.reshape(-1, 1, 2)], False, (255, 128, 0), 1, cv2.LINE_AA)
        for x, y in pts:
            cv2.circle(canvas, (int(x), int(y)), 3, (0, 200, 0), -1, cv2.LINE_AA)
        cv2.circle(canvas, (int(pts[0, 0]), int(pts[0, 1])), 8, (0, 0, 255), 2, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", canvas)
    assert ok
    return png.tobytes()


def data_url(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
