"""A sphere_target view's annotated image: the whole frame reduced, each outline's rim
points (green where measured, grey where it measured nothing), the sphere's id where it was
identified and the reason where a view or a sphere was left out; the centre's image from
the cone (red cross) beside the ellipse centre the naive method would take (blue dot)."""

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

WIDTH_PX = 1800  # the frame is shown this wide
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
    s = WIDTH_PX / image.shape[1]
    canvas = cv2.resize(image, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    labels = _labels(result, params, role)
    cam = camera[0]
    for k, (outline, cone) in enumerate(zip(view.outlines, view.cones, strict=True)):
        colour = USED if k in labels and not labels[k].endswith("left out") else LEFT_OUT
        for p in outline.points[:: max(1, len(outline.points) // 120)] * s:
            cv2.circle(canvas, (int(p[0]), int(p[1])), 1, colour, -1, cv2.LINE_AA)
        c = outline.coarse.centre * s
        cv2.circle(canvas, (int(c[0]), int(c[1])), 2, ELLIPSE_CENTRE, -1, cv2.LINE_AA)
        text = labels.get(k, view.problems[k] or "not matched in another view")
        if cone is not None:
            x, y = cone.centre_image(cam) * s
            cv2.drawMarker(canvas, (int(x), int(y)), CONE_CENTRE, cv2.MARKER_CROSS, 10, 1)
        r = max(outline.coarse.a, outline.coarse.b) * s
        at = (int(c[0] + r + 4), int(c[1] + 5))
        cv2.putText(canvas, text, at, FONT, 0.5, (0, 220, 255), 1, cv2.LINE_AA)
    tcp = result.pose.tcp[:3]
    _, R, t = camera
    x, y = project_points((R @ tcp + t)[None], cam)[0] * s
    cv2.drawMarker(canvas, (int(x), int(y)), (255, 0, 255), cv2.MARKER_DIAMOND, 14, 2)
    legend = [
        f"camera {role}: green rim points: spheres measured; grey: left out (label says why)",
        "red cross: the sphere centre's image from the cone; blue dot: the outline's centre",
        "magenta diamond: the TCP",
    ]
    return Overlay(name, with_legend(canvas, legend))
