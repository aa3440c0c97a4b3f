"""The annotated image of a planar_gauge job, legible at the size the job page shows it."""

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose, plane_to_image
from measurement.drawing import (
    FONT,
    MIN_WIDTH_PX,
    PAPER,
    SHIFT,
    feature_text,
    polyline,
    with_legend,
)
from measurement.images import to_display_bgr
from measurement.pipelines.base import MeasuredFeature, Overlay
from measurement.planar.edges import RegionEdge, edge_curve
from measurement.planar.recipe import PlanarGaugeParams

MARGIN_PX = 40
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
        polyline(canvas, to_canvas(outlines[region.name]), REGION, closed=True)
        for pts, colour in ((f.points_px[f.inliers], INLIER), (f.points_px[~f.inliers], OUTLIER)):
            for p in np.round(to_canvas(pts) * (1 << SHIFT)).astype(np.int32):
                cv2.circle(
                    canvas, (int(p[0]), int(p[1])), 2 << SHIFT, colour, -1, cv2.LINE_AA, SHIFT
                )
        curve = plane_to_image(edge_curve(f.edge, region), camera, measuring)
        polyline(canvas, to_canvas(curve), FIT)
        corner = to_canvas(outlines[region.name]).min(axis=0)
        _label(canvas, region.name, (int(corner[0]), int(corner[1]) - 6), REGION)
    legend = [feature_text(f) for f in features]
    return Overlay(name="planar_overlay.png", image=with_legend(canvas, legend))


def _label(
    canvas: np.ndarray, text: str, at: tuple[int, int], colour: tuple[int, int, int]
) -> None:
    """Text on a white box, kept inside the canvas (one drawing: no outline to fall out of line)."""
    (tw, th), base = cv2.getTextSize(text, FONT, 0.5, 1)
    x = int(np.clip(at[0], 2, max(canvas.shape[1] - tw - 2, 2)))
    y = int(np.clip(at[1], th + 4, canvas.shape[0] - base - 2))
    cv2.rectangle(canvas, (x - 2, y - th - 3), (x + tw + 2, y + base), PAPER, -1)
    cv2.putText(canvas, text, (x, y), FONT, 0.5, colour, 1, cv2.LINE_AA)
