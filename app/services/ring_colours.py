"""Proposing a flange_pose recipe's ring colour from a point or box a person marked on one
image, and showing what the proposed thresholds select; nothing is stored."""

from dataclasses import dataclass
from typing import BinaryIO

import cv2
import numpy as np

from app.blobs import BlobStore
from app.errors import Unprocessable
from app.images import load_pixels
from app.services.target_check import CHECK_MAX_PIXELS, OVERLAY_SIDE_PX, detection_slot
from app.services.uploads import staged_image
from app.settings import Settings
from measurement.drawing import polyline
from measurement.errors import MeasurementError
from measurement.flange.overlay import ELLIPSE
from measurement.flange.segment import Proposal, RingBlob, eight_bit, find_ring, propose_thresholds

Box = tuple[int, int, int, int]
TINT = (255, 160, 0)  # BGR azure: apart from the ring's red-orange
MARKED = (0, 220, 255)  # BGR yellow


@dataclass(frozen=True, eq=False)
class RingColours:
    """The proposal, the ring found with it or why none was, and the preview (PNG)."""

    proposal: Proposal
    ring_problem: str | None
    preview_png: bytes


def marked_box(x: int | None, y: int | None, box: str | None) -> Box:
    """The marked pixels as propose_thresholds takes them: a point (x, y) or a box
    "x0,y0,x1,y1"; 422 unless exactly one of the two is given, well formed."""
    if box is None:
        if x is None or y is None:
            raise Unprocessable(
                "mark the ring: give x and y (a point clicked on it) or box "
                '("x0,y0,x1,y1", a box drawn on it)',
                "no_mark",
            )
        return x, y, x, y
    if x is not None or y is not None:
        raise Unprocessable("give either x and y or box, not both", "no_mark")
    try:
        x0, y0, x1, y1 = (int(v) for v in box.split(","))
    except ValueError:
        raise Unprocessable(
            f'box {box!r}: four whole pixel numbers "x0,y0,x1,y1" expected', "invalid_box"
        ) from None
    return x0, y0, x1, y1


def _colour_frame(pixels: np.ndarray) -> np.ndarray:
    """The BGR frame the ring's colour is picked from (an alpha channel dropped)."""
    if pixels.ndim != 3:
        raise Unprocessable(
            "the image is grey: the ring is found by its colour, so upload a colour capture "
            "from the cell's cameras",
            "not_colour",
        )
    return pixels[..., :3]


def _check_inside(box: Box, pixels: np.ndarray) -> None:
    H, W = pixels.shape[:2]
    x0, y0, x1, y1 = box
    if min(x0, x1) < 0 or min(y0, y1) < 0 or max(x0, x1) >= W or max(y0, y1) >= H:
        raise Unprocessable(
            f"the mark ({x0}, {y0})-({x1}, {y1}) lies outside the {W}x{H} image: mark the "
            "ring inside it (pixels 0 to width - 1, 0 to height - 1)",
            "outside_image",
        )


def propose_ring_colours(
    blobs: BlobStore, settings: Settings, source: BinaryIO, filename: str, box: Box
) -> RingColours:
    """Thresholds for the colour marked in one uploaded image, checked by the ring finder
    the pipeline runs; in the web process, in one of the detection slots."""
    with detection_slot():
        with staged_image(blobs, settings, source, filename, CHECK_MAX_PIXELS) as staged:
            bgr = _colour_frame(load_pixels(staged[2]))
        _check_inside(box, bgr)
        try:
            proposal = propose_thresholds(bgr, box)
        except MeasurementError as exc:  # grey pixels marked
            raise Unprocessable(str(exc), "unusable_mark") from exc
        ring: RingBlob | None = None
        problem = None
        try:
            ring = find_ring(bgr, proposal.colours)
        except MeasurementError as exc:
            problem = str(exc)
        return RingColours(proposal, problem, _preview(bgr, proposal.mask, ring, box))


def _preview(bgr: np.ndarray, mask: np.ndarray, ring: RingBlob | None, box: Box) -> bytes:
    """The image (its longer side reduced to OVERLAY_SIDE_PX) with the mask tinted, the
    mark outlined and the ring's two ellipses drawn."""
    image = eight_bit(bgr)
    scale = min(1.0, OVERLAY_SIDE_PX / max(image.shape[:2]))
    size = (round(image.shape[1] * scale), round(image.shape[0] * scale))
    canvas = cv2.resize(image, size, interpolation=cv2.INTER_AREA).astype(np.float32)
    # the mask's share of each preview pixel, so that a thin ring stays visible when reduced
    share = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA)[..., None]
    canvas = canvas * (1 - 0.6 * share) + np.array(TINT, np.float32) * (0.6 * share)
    out = np.ascontiguousarray(np.clip(canvas, 0, 255).astype(np.uint8))
    x0, y0, x1, y1 = (round((v + 0.5) * scale - 0.5) for v in box)
    if (x0, y0) == (x1, y1):
        cv2.drawMarker(out, (x0, y0), MARKED, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    else:
        cv2.rectangle(out, (x0, y0), (x1, y1), MARKED, 1, cv2.LINE_AA)
    if ring is not None:
        t = np.linspace(0, 2 * np.pi, 240)
        for ellipse in (ring.outer, ring.inner):
            polyline(out, (ellipse.points(t)[0] + 0.5) * scale - 0.5, ELLIPSE, True, 2)
    ok, png = cv2.imencode(".png", out)
    assert ok
    return png.tobytes()
