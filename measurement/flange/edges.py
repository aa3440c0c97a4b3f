"""Subpixel edge points of the ring's two contours in one frame, and an ellipse per contour.

The edges are located on a colour-contrast image, not on grey: the frame projected on the
difference between the ring's mean colour and its surround's, less its grey part where
enough is left. The face's grey texture and the lighting's level then barely move the
edges, and the ring stays a step where its grey value matches its surround's. Each point is
the logistic edge (measurement.edges) on a profile along the coarse ellipse's normal, only
where the contour was seen (an arm across the ring leaves a gap), moved out by the blur's
curvature offset sigma^2 / (2 rho).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from measurement.consistency import correlation_factor
from measurement.edges import LOGISTIC_TO_GAUSS_SIGMA, refine_edge_points
from measurement.errors import DegenerateFit, MeasurementError
from measurement.fitting import (
    EllipseFit,
    fit_ellipse,
    fit_ellipse_direct,
    fit_rejecting_outliers,
)
from measurement.flange.segment import ARC_BINS, Ellipse, RingBlob

MIN_POINTS = 24
MIN_WIDTH_PX = 4.5  # at 4 px the two edges' blurs pushed the diameters 0.5 mm (5 u) apart


@dataclass(frozen=True, eq=False)
class ContourEdge:
    """One contour's subpixel points (N, 2) in frame pixels, ordered along it, with the
    ellipse fitted to them; sigma_px: the points' scatter about it (RMS), correlation: how
    much neighbouring residuals share (the factor on a fit's standard deviations)."""

    points: np.ndarray
    ellipse: EllipseFit
    sigma_px: float
    correlation: float


@dataclass(frozen=True, eq=False)
class RingEdges:
    inner: ContourEdge
    outer: ContourEdge


def contrast_image(bgr: np.ndarray, blob: RingBlob) -> np.ndarray:
    """(H, W) float32: the frame projected on the ring's colour against its surround's, over
    the ring's box (zero elsewhere: no profile reaches there)."""
    ys, xs = np.nonzero(blob.mask)
    margin = 16
    y0, x0 = max(int(ys.min()) - margin, 0), max(int(xs.min()) - margin, 0)
    y1, x1 = int(ys.max()) + margin + 1, int(xs.max()) + margin + 1
    img = bgr[y0:y1, x0:x1].astype(np.float32)
    ring = blob.mask[y0:y1, x0:x1]
    band = cv2.dilate(ring.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    surround = band & ~ring
    if not surround.any():
        raise MeasurementError("the ring fills the frame: no surround to find its edges on")
    d = img[ring].mean(axis=0) - img[surround].mean(axis=0)
    grey = np.ones(3) / np.sqrt(3.0)
    chroma = d - (d @ grey) * grey
    if np.linalg.norm(chroma) > 0.5 * np.linalg.norm(d):
        d = chroma
    d = d / max(float(np.linalg.norm(d)), 1e-9)
    out = np.zeros(blob.mask.shape, np.float32)
    out[y0:y1, x0:x1] = img @ d.astype(np.float32)
    return out


def _curvature_radius(e: Ellipse, t: np.ndarray) -> np.ndarray:
    return (e.a**2 * np.sin(t) ** 2 + e.b**2 * np.cos(t) ** 2) ** 1.5 / (e.a * e.b)


def contour_edge(
    contrast: np.ndarray, coarse: Ellipse, seen: np.ndarray, half_length: int, what: str
) -> ContourEdge:
    """The subpixel points of one contour along the coarse ellipse's normals (about one per
    pixel of its length, in the bins it was seen in) and the ellipse fitted to them, the
    points more than 4 robust sigmas off it left out."""
    n = int(np.clip(np.pi * (3 * (coarse.a + coarse.b) / 2), 64, 20000))
    t = np.linspace(-np.pi, np.pi, n, endpoint=False)
    t = t[seen[((t + np.pi) / (2 * np.pi) * ARC_BINS).astype(int) % ARC_BINS]]
    start, normals = coarse.points(t)
    # the start points lie on the coarse ellipse at every phase of the pixel grid: one pass
    edge = refine_edge_points(contrast, start, normals, half_length, recentre=False)
    sigma = edge.width * LOGISTIC_TO_GAUSS_SIGMA
    points = edge.points + normals * (sigma**2 / (2 * _curvature_radius(coarse, t)))[:, None]
    points = points[edge.valid]
    if len(points) < MIN_POINTS:
        raise MeasurementError(
            f"the ring's {what} contour shows no clear edge ({len(points)} points)"
        )
    try:  # outliers judged by the direct fit (cheap), the kept points fitted orthogonally
        _, keep = fit_rejecting_outliers(points, fit_ellipse_direct, lambda m, p: m.distances(p))
        fit = fit_ellipse(points[keep])
    except (DegenerateFit, np.linalg.LinAlgError) as exc:
        raise MeasurementError(f"no ellipse fits the ring's {what} contour: {exc}") from exc
    kept = points[keep]
    residuals = fit.distances(kept)
    return ContourEdge(
        kept,
        fit,
        float(np.sqrt(np.mean(residuals**2))),
        correlation_factor(residuals),
    )


def ring_edges(bgr: np.ndarray, blob: RingBlob) -> RingEdges:
    """Both contours' edges; profiles half as long as the ring is narrow (3 to 8 px) so a
    profile sees one edge only: a ring narrower than MIN_WIDTH_PX is refused (profiles of
    3 px each side reach the other edge's blur: a 250 mm ring 4 px wide read 0.5 mm large,
    5 u, rendered at quarter scale)."""
    width = min(blob.outer.a - blob.inner.a, blob.outer.b - blob.inner.b)
    if width < MIN_WIDTH_PX:
        raise MeasurementError(
            f"the ring is {width:.1f} px wide in the image (at least {MIN_WIDTH_PX} px needed "
            "to find both its edges): come closer, or use a longer lens"
        )
    half_length = int(np.clip(0.45 * width, 3, 8))
    contrast = contrast_image(bgr, blob)
    return RingEdges(
        inner=contour_edge(contrast, blob.inner, blob.inner_seen, half_length, "inner"),
        outer=contour_edge(contrast, blob.outer, blob.outer_seen, half_length, "outer"),
    )
