"""The annotated image of a planar_gauge job."""

from collections.abc import Mapping

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose, plane_to_image
from measurement.images import to_display_bgr
from measurement.pipelines.base import Overlay
from measurement.planar.edges import RegionEdge, edge_curve
from measurement.planar.recipe import PlanarGaugeParams

SHIFT = 4  # subpixel bits for cv2's anti-aliased polylines
MARGIN_PX = 60


def draw_overlay(
    stacked: np.ndarray,
    params: PlanarGaugeParams,
    found: Mapping[str, RegionEdge],
    values: np.ndarray,
    camera: CameraIntrinsics,
    measuring: PlanePose,
) -> Overlay:
    """Regions (blue), edge points used (green) and rejected (red), fitted edges (yellow) and
    the values, cropped to the regions with a margin."""
    canvas = to_display_bgr(
        np.clip(stacked, 0, 255).astype(np.uint8) if stacked.max() <= 255 else stacked
    )
    outlines = [plane_to_image(r.outline(), camera, measuring) for r in params.regions]
    for px in outlines:
        _polyline(canvas, px, (255, 128, 0))
    h, w = canvas.shape[:2]
    for region in params.regions:
        f = found[region.name]
        xs = np.clip(np.round(f.points_px[:, 0]).astype(int), 0, w - 1)
        ys = np.clip(np.round(f.points_px[:, 1]).astype(int), 0, h - 1)
        canvas[ys[f.inliers], xs[f.inliers]] = (0, 200, 0)
        canvas[ys[~f.inliers], xs[~f.inliers]] = (0, 0, 255)
        _polyline(
            canvas, plane_to_image(edge_curve(f.edge, region), camera, measuring), (0, 220, 255)
        )
    everything = np.vstack(outlines)
    x0, y0 = np.maximum(np.floor(everything.min(axis=0)).astype(int) - MARGIN_PX, 0)
    x1, y1 = np.minimum(np.ceil(everything.max(axis=0)).astype(int) + MARGIN_PX, [w, h])
    crop = np.ascontiguousarray(canvas[y0:y1, x0:x1])
    for k, (m, v) in enumerate(zip(params.measurements, values, strict=True)):
        text, at = f"{m.feature} = {v:.4f} {m.unit}", (10, 24 + 22 * k)
        for colour, thickness in (((0, 0, 0), 3), ((0, 220, 255), 1)):  # outlined text
            cv2.putText(
                crop, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, thickness, cv2.LINE_AA
            )
    return Overlay(name="planar_overlay.png", image=crop)


def _polyline(canvas: np.ndarray, px: np.ndarray, colour: tuple[int, int, int]) -> None:
    pts = np.round(px * (1 << SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(canvas, [pts], False, colour, 1, cv2.LINE_AA, SHIFT)
