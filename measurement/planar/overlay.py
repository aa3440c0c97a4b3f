"""The annotated image of a planar_gauge job, legible at the size the job page shows it."""

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose, plane_to_image
from measurement.images import to_display_bgr
from measurement.pipelines.base import MeasuredFeature, Overlay
from measurement.planar.edges import RegionEdge, edge_curve
from measurement.planar.recipe import PlanarGaugeParams

SHIFT = 4  # subpixel bits for cv2's anti-aliased drawing
MARGIN_PX = 40
MIN_WIDTH_PX = 720  # a crop narrower than this is enlarged (by a whole factor, at most 8)
FONT, FONT_SCALE, LINE_PX = cv2.FONT_HERSHEY_SIMPLEX, 0.6, 26
INK, PAPER = (30, 30, 30), (255, 255, 255)
REGION, INLIER, OUTLIER, FIT = (255, 128, 0), (0, 170, 0), (0, 0, 255), (0, 200, 255)


def draw_overlay(
    stacked: np.ndarray,
    params: PlanarGaugeParams,
    found: Mapping[str, RegionEdge],
    features: Sequence[MeasuredFeature],
    camera: CameraIntrinsics,
    measuring: PlanePose,
) -> Overlay:
    """The regions cropped with a margin and enlarged: their outlines and names (blue), edge
    points used (green) and rejected (red), fitted edges (yellow); above, a legend with each
    feature's value and standard uncertainty as the job's table gives them."""
    image = to_display_bgr(
        np.clip(stacked, 0, 255).astype(np.uint8) if stacked.max() <= 255 else stacked
    )
    h, w = image.shape[:2]
    outlines = {r.name: plane_to_image(r.outline(), camera, measuring) for r in params.regions}
    everything = np.vstack(list(outlines.values()))
    x0, y0 = np.maximum(np.floor(everything.min(axis=0)).astype(int) - MARGIN_PX, 0)
    x1, y1 = np.minimum(np.ceil(everything.max(axis=0)).astype(int) + MARGIN_PX, [w, h])
    zoom = int(np.clip(np.ceil(MIN_WIDTH_PX / max(x1 - x0, 1)), 1, 8))
    crop = image[y0:y1, x0:x1]
    canvas = cv2.resize(crop, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_LINEAR)

    def to_canvas(px: np.ndarray) -> np.ndarray:  # pixel centres stay centres when enlarged
        return (px - [x0, y0] + 0.5) * zoom - 0.5

    for region in params.regions:
        f = found[region.name]
        _polyline(canvas, to_canvas(outlines[region.name]), REGION, closed=True)
        for pts, colour in ((f.points_px[f.inliers], INLIER), (f.points_px[~f.inliers], OUTLIER)):
            for p in np.round(to_canvas(pts) * (1 << SHIFT)).astype(np.int32):
                cv2.circle(
                    canvas, (int(p[0]), int(p[1])), 2 << SHIFT, colour, -1, cv2.LINE_AA, SHIFT
                )
        curve = plane_to_image(edge_curve(f.edge, region), camera, measuring)
        _polyline(canvas, to_canvas(curve), FIT)
        corner = to_canvas(outlines[region.name]).min(axis=0)
        _label(canvas, region.name, (int(corner[0]), int(corner[1]) - 6), REGION)
    legend = [feature_text(f) for f in features]
    return Overlay(name="planar_overlay.png", image=_with_legend(canvas, legend))


def feature_text(f: MeasuredFeature) -> str:
    if f.value is None:
        return f"{f.name}: not measured"
    u = "" if f.uncertainty is None else f" (u {f.uncertainty:.4f})"
    return f"{f.name} = {f.value:.4f} {f.unit}{u}"


def _with_legend(canvas: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """The canvas under a white band of text lines, widened where a line is longer."""
    widest = max((cv2.getTextSize(t, FONT, FONT_SCALE, 1)[0][0] for t in lines), default=0)
    width = max(canvas.shape[1], widest + 20)
    band = np.full((LINE_PX * len(lines) + 12, width, 3), PAPER, np.uint8)
    for k, text in enumerate(lines):
        cv2.putText(band, text, (10, LINE_PX * (k + 1)), FONT, FONT_SCALE, INK, 1, cv2.LINE_AA)
    body = np.full((canvas.shape[0], width, 3), PAPER, np.uint8)
    body[:, : canvas.shape[1]] = canvas
    return np.vstack([band, body])


def _label(
    canvas: np.ndarray, text: str, at: tuple[int, int], colour: tuple[int, int, int]
) -> None:
    """Text on a white box, kept inside the canvas (one drawing: no outline to fall out of line)."""
    (tw, th), base = cv2.getTextSize(text, FONT, 0.5, 1)
    x = int(np.clip(at[0], 2, max(canvas.shape[1] - tw - 2, 2)))
    y = int(np.clip(at[1], th + 4, canvas.shape[0] - base - 2))
    cv2.rectangle(canvas, (x - 2, y - th - 3), (x + tw + 2, y + base), PAPER, -1)
    cv2.putText(canvas, text, (x, y), FONT, 0.5, colour, 1, cv2.LINE_AA)


def _polyline(
    canvas: np.ndarray,
    px: np.ndarray,
    colour: tuple[int, int, int],
    closed: bool = False,
    thickness: int = 1,
) -> None:
    pts = np.round(px * (1 << SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(canvas, [pts], closed, colour, thickness, cv2.LINE_AA, SHIFT)
