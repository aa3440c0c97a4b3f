"""The stack's own repeatability against the fits' stated uncertainty."""

from collections.abc import Sequence

import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose
from measurement.consistency import Consistency
from measurement.gauging import FORM_KINDS
from measurement.pipelines.base import InputImage
from measurement.planar.dimensions import dimensions, fit_uncertainties
from measurement.planar.edges import locate_edges, stack_frames
from measurement.planar.recipe import PlanarGaugeParams

REPEAT_CHECK = "the stack's two halves (even and odd frames: their dimensions' differences)"


def split_half_check(
    images: Sequence[InputImage],
    params: PlanarGaugeParams,
    camera: CameraIntrinsics,
    plane: PlanePose,
    contours: tuple[np.ndarray, np.ndarray],
) -> Consistency | None:
    """The dimensions measured on the even and on the odd frames alone differ, for each
    measurement but form, by noise whose variance the two halves' fits state (the Type B per
    edge, the same in both, cancels). None for fewer than 2 frames.

    contours: the full stack's pixel contours and normals (edges.edge_contours)."""
    if len(images) < 2:
        return None
    halves = []
    for half in (images[0::2], images[1::2]):
        found = locate_edges(stack_frames(half, camera), params, camera, plane, contours, False)
        fitted = {name: f.edge for name, f in found.items()}
        halves.append((dimensions(params, fitted), fit_uncertainties(params, fitted)))
    (a, ua), (b, ub) = halves
    chi2, dof = 0.0, 0
    for k, m in enumerate(params.measurements):
        if m.kind in FORM_KINDS or not ua[k] > 0 or not ub[k] > 0:
            continue
        chi2 += float((a[k] - b[k]) ** 2 / (ua[k] ** 2 + ub[k] ** 2))
        dof += 1
    return Consistency(REPEAT_CHECK, chi2, dof) if dof else None
