"""A flange frame's annotated images: per camera, the ring cropped and enlarged, its edge
points, the ellipses fitted to them (green), the fitted 3D circles projected (orange), the
ellipse's centre (blue) and the image of the circle's centre (red), which perspective sets
apart; above, the pose's features as the job's table gives them."""

from collections.abc import Sequence

import cv2
import numpy as np

from measurement.camera import project_points
from measurement.drawing import MIN_WIDTH_PX, SHIFT, feature_text, polyline, with_legend
from measurement.fitting import EllipseFit
from measurement.flange.circle3d import RingView, tangent_basis
from measurement.flange.pose import FlangePose
from measurement.flange.segment import Ellipse, eight_bit
from measurement.pipelines.base import MeasuredFeature, Overlay

MARGIN_PX = 30
EDGE, ELLIPSE, CIRCLE = (0, 170, 0), (60, 200, 60), (0, 140, 255)
ELLIPSE_CENTRE, CIRCLE_CENTRE = (255, 80, 0), (0, 0, 255)


def _ellipse_points(fit: EllipseFit) -> np.ndarray:
    return Ellipse.of_fit(fit).points(np.linspace(0, 2 * np.pi, 240))[0]


def _mark(canvas: np.ndarray, at: np.ndarray, colour: tuple[int, int, int], cross: bool) -> None:
    p = np.round(at * (1 << SHIFT)).astype(np.int32)
    r = 6 << SHIFT
    if cross:
        for d in ((r, r), (r, -r)):
            cv2.line(canvas, tuple(p - d), tuple(p + d), colour, 2, cv2.LINE_AA, SHIFT)
    else:
        cv2.circle(canvas, (int(p[0]), int(p[1])), 4 << SHIFT, colour, -1, cv2.LINE_AA, SHIFT)


def view_overlay(
    name: str,
    frame: np.ndarray,
    view: RingView,
    pose: FlangePose,
    features: Sequence[MeasuredFeature],
) -> Overlay:
    cam, R, t = view.camera
    image = eight_bit(frame)
    h, w = image.shape[:2]
    outer = view.outer.ellipse
    box = _ellipse_points(outer)
    x0, y0 = np.maximum(np.floor(box.min(axis=0)).astype(int) - MARGIN_PX, 0)
    x1, y1 = np.minimum(np.ceil(box.max(axis=0)).astype(int) + MARGIN_PX, [w, h])
    zoom = int(np.clip(np.ceil(MIN_WIDTH_PX / max(x1 - x0, 1)), 1, 8))
    canvas = cv2.resize(image[y0:y1, x0:x1], None, fx=zoom, fy=zoom)

    def to_canvas(px: np.ndarray) -> np.ndarray:
        return (px - [x0, y0] + 0.5) * zoom - 0.5

    u, v = tangent_basis(pose.normal)
    a = np.linspace(0, 2 * np.pi, 240)
    for contour, radius in zip(
        (view.inner, view.outer),
        pose.radii if pose.radii is not None else (None, None),
        strict=True,
    ):
        for p in to_canvas(contour.points[:: max(1, len(contour.points) // 200)]):
            q = np.round(p * (1 << SHIFT)).astype(np.int32)
            cv2.circle(canvas, (int(q[0]), int(q[1])), 1 << SHIFT, EDGE, -1, cv2.LINE_AA, SHIFT)
        e = contour.ellipse
        polyline(canvas, to_canvas(_ellipse_points(e)), ELLIPSE)
        if radius is not None:
            ring = pose.centre + radius * (np.outer(np.cos(a), u) + np.outer(np.sin(a), v))
            polyline(canvas, to_canvas(project_points(ring @ R.T + t, cam)), CIRCLE)
    _mark(canvas, to_canvas(outer.centre), ELLIPSE_CENTRE, cross=False)
    centre_px = project_points((R @ pose.centre + t)[None], cam)[0]
    _mark(canvas, to_canvas(centre_px), CIRCLE_CENTRE, cross=True)
    legend = [
        f"red cross: the centre measured ({pose.method}); blue dot: the outer ellipse's centre",
        *(feature_text(f) for f in features),
    ]
    return Overlay(name=name, image=with_legend(canvas, legend))
