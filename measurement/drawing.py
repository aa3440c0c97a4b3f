"""What the annotated images share: text legible at the job page's size, one drawing per
text (OpenCV 5.1 drew outlined text twice, out of line), subpixel polylines."""

from collections.abc import Sequence

import cv2
import numpy as np

from measurement.pipelines.base import MeasuredFeature

SHIFT = 4  # subpixel bits for cv2's anti-aliased drawing
MIN_WIDTH_PX = 720  # a crop narrower than this is enlarged (by a whole factor, at most 8)
FONT, FONT_SCALE, LINE_PX = cv2.FONT_HERSHEY_SIMPLEX, 0.6, 26
INK, PAPER = (30, 30, 30), (255, 255, 255)


def feature_text(f: MeasuredFeature) -> str:
    if f.value is None:
        return f"{f.name}: not measured"
    u = "" if f.uncertainty is None else f" (u {f.uncertainty:.4f})"
    return f"{f.name} = {f.value:.4f} {f.unit}{u}"


def with_legend(canvas: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """The canvas under a white band of text lines, widened where a line is longer."""
    widest = max((cv2.getTextSize(t, FONT, FONT_SCALE, 1)[0][0] for t in lines), default=0)
    width = max(canvas.shape[1], widest + 20)
    band = np.full((LINE_PX * len(lines) + 12, width, 3), PAPER, np.uint8)
    for k, text in enumerate(lines):
        cv2.putText(band, text, (10, LINE_PX * (k + 1)), FONT, FONT_SCALE, INK, 1, cv2.LINE_AA)
    body = np.full((canvas.shape[0], width, 3), PAPER, np.uint8)
    body[:, : canvas.shape[1]] = canvas
    return np.vstack([band, body])


def polyline(
    canvas: np.ndarray,
    px: np.ndarray,
    colour: tuple[int, int, int],
    closed: bool = False,
    thickness: int = 1,
) -> None:
    pts = np.round(px * (1 << SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(canvas, [pts], closed, colour, thickness, cv2.LINE_AA, SHIFT)
