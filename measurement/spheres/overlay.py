"""A sphere_target view's annotated image: the part of the frame the outlines lie in, each
outline's rim points (green where measured, grey where it measured nothing), the sphere's id
where it was identified and the reason where a view or a sphere was left out; the centre's
image from the cone (red cross) beside the ellipse centre the naive method would take (blue
dot), and the TCP (magenta)."""

from collections.abc import Mapping

import cv2
import numpy as np

from measurement.camera import project_points
from measurement.drawing import FONT, with_legend
from measurement.geometry import PosedCamera
from measurement.images import to_display_bgr, to_grey
from measurement.pipelines.base import Overlay
from measurement.spheres.measure import SetResult, ViewCones
from measurement.spheres.recipe import SphereTargetParams

WIDTH_PX = 1800  # the outlines' region is shown this large (enlarged at most MAX_ZOOM times)
MAX_ZOOM = 2.0
MARGIN_PX = 80
USED, LEFT_OUT = (0, 190, 0), (150, 150, 150)
CONE_CENTRE, ELLIPSE_CENTRE = (0, 0, 255), (255, 80, 0)


def _labels(result: SetResult, params: SphereTargetParams, role: str) -> Mapping[int, str]:
    """By cone index of the view: the sphere's id (or why it was left out)."""
    ids = params.artefact.ids
    out = {}
    cones = list(result.views[role].cones)
    for rep in result.spheres:
        cone = rep.sphere.cones.get(role)
        if cone is None:
            continue
        k = next(i for i, c in enumerate(cones) if c is cone)
        name = ids[rep.index] if rep.index is not None else "?"
        out[k] = name if not rep.problem else f"{name}: left out"
    return out


def view_overlay(
    name: str,
    frame: np.ndarray,
    view: ViewCones,
    result: SetResult,
    params: SphereTargetParams,
    role: str,
    camera: PosedCamera,
) -> Overlay:
    image = to_display_bgr(to_grey(frame))
    cam, R, t = camera
    tcp_px = project_points((R @ result.pose.tcp[:3] + t)[None], cam)[0]
    ends = [tcp_px] + [
        o.coarse.centre + sign * max(o.coarse.a, o.coarse.b)
        for o in view.outlines
        for sign in (-1, 1)
    ]
    h, w = image.shape[:2]
    x0, y0 = np.clip(np.floor(np.min(ends, axis=0)) - MARGIN_PX, 0, [w - 1, h - 1]).astype(int)
    x1, y1 = np.clip(np.ceil(np.max(ends, axis=0)) + MARGIN_PX, [x0 + 1, y0 + 1], [w, h]).astype(
        int
    )
    s = min(WIDTH_PX / max(x1 - x0, y1 - y0), MAX_ZOOM)
    canvas = cv2.resize(image[y0:y1, x0:x1], None, fx=s, fy=s, interpolation=cv2.INTER_AREA)

    def at(px: np.ndarray) -> tuple[int, int]:
        q = (px - [x0, y0]) * s
        return int(q[0]), int(q[1])

    labels = _labels(result, params, role)
    for k, (outline, cone) in enumerate(zip(view.outlines, view.cones, strict=True)):
        colour = USED if k in labels and not labels[k].endswith("left out") else LEFT_OUT
        for p in outline.points[:: max(1, len(outline.points) // 120)]:
            cv2.circle(canvas, at(p), 1, colour, -1, cv2.LINE_AA)
        cv2.circle(canvas, at(outline.coarse.centre), 2, ELLIPSE_CENTRE, -1, cv2.LINE_AA)
        text = labels.get(k, view.problems[k] or "not matched in another view")
        if cone is not None:
            cv2.drawMarker(canvas, at(cone.centre_image(cam)), CONE_CENTRE, cv2.MARKER_CROSS, 10, 1)
        r = max(outline.coarse.a, outline.coarse.b)
        cv2.putText(
            canvas,
            text,
            at(outline.coarse.centre + np.array([r + 4, 5 / s])),
            FONT,
            0.5,
            (0, 220, 255),
            1,
            cv2.LINE_AA,
        )
    cv2.drawMarker(canvas, at(tcp_px), (255, 0, 255), cv2.MARKER_DIAMOND, 14, 2)
    legend = [
        f"camera {role}: green rim points: spheres measured; grey: left out (label says why)",
        "red cross: the sphere centre's image from the cone; blue dot: the outline's centre",
        "magenta diamond: the TCP",
    ]
    return Overlay(name, with_legend(canvas, legend))
