"""A hole_array job's annotated images: each station's reference frame with its holes, and the
extraction's stage windows."""

from collections.abc import Sequence

import cv2
import numpy as np

from measurement.holes.extract import (
    stage_montage,
)
from measurement.holes.recipe import HoleArrayParams
from measurement.holes.station import StationReport
from measurement.images import to_display_bgr
from measurement.pipelines.base import (
    Overlay,
)

OVERLAY_WIDTH_PX = 1600


def station_overlays(
    reports: Sequence[StationReport], params: HoleArrayParams
) -> tuple[Overlay, ...]:
    out = []
    for r in reports:
        if r.image is None:
            continue
        out.append(_station_overlay(r, params))
        if params.stage_images:
            for role, found in zip(params.roles, r.extractions, strict=True):
                if found.holes:
                    out.append(
                        Overlay(f"station{r.station}_{role}_stages.png", stage_montage(found.holes))
                    )
    return tuple(out)


def _station_overlay(report: StationReport, params: HoleArrayParams) -> Overlay:
    """The reference camera's frame, reduced: rim points (green), hole ids (yellow), the
    station's status."""
    image = report.image
    assert image is not None
    step = max(1, -(-image.shape[1] // OVERLAY_WIDTH_PX))
    scale = 1.0 / step
    small = np.ascontiguousarray(image[::step, ::step])  # a preview: no need to average
    canvas = to_display_bgr(small if small.ndim == 2 else cv2.cvtColor(small, cv2.COLOR_BGR2GRAY))
    first = report.extractions[0] if report.extractions else None
    for k, hole in enumerate(first.holes if first else ()):
        pts = np.round(hole.rim_px * scale).astype(int)
        pts = pts[
            (pts[:, 0] >= 0)
            & (pts[:, 0] < canvas.shape[1])
            & (pts[:, 1] >= 0)
            & (pts[:, 1] < canvas.shape[0])
        ]
        canvas[pts[:, 1], pts[:, 0]] = (0, 200, 0)
        x, y = hole.rim_px.mean(axis=0) * scale
        cv2.putText(
            canvas,
            report.labels.get(k, "?"),
            (int(x) + 12, int(y) - 12),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (0, 220, 255),
            2,
            cv2.LINE_AA,
        )
    status = report.error or (f"missing {', '.join(report.missing)}" if report.missing else "ok")
    cv2.putText(
        canvas,
        f"station {report.station}: {status}"[:120],
        (10, 28),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.7,
        (0, 220, 255),
        2,
        cv2.LINE_AA,
    )
    return Overlay(f"station{report.station}_holes.png", canvas)
