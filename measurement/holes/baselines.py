"""Plain detectors to compare the edge-enhancement algorithm with, giving hole centres the
stereo stage takes as it takes the main detector's (ideal pixels):

- circular Hough transform (OpenCV's HOUGH_GRADIENT_ALT) on the search window (paper 000);
- k-medoids of the foreground pixels of the regions that pass the same region-property
  filter (stages 0-4), one cluster per region (paper 000);
- the plain OpenCV way: Otsu's threshold, each dark region's outer contour, fitEllipse.

Neither gives rim points (no diameter on the plane) nor a covariance from data: the centre
is given the standard deviation that detector typically reaches (docs: accuracy.md).
"""

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.distance import cdist

from measurement.camera import CameraIntrinsics
from measurement.errors import PatternNotFound
from measurement.fitting import EllipseFit
from measurement.holes.extract import (
    EdgeEnhancement,
    Region,
    RegionLimits,
    binarise,
    candidate_regions,
    grey_frames,
    ideal_pixels,
    roi_window,
)

HOUGH_SIGMA_PX = 0.3
KMEDOIDS_SIGMA_PX = 0.5
THRESHOLD_SIGMA_PX = 0.04
KMEDOIDS_SAMPLE = 2000


@dataclass(frozen=True, eq=False)
class BaselineHole:
    """A hole from a baseline detector: its circle as an ellipse (ideal pixels) and no rim."""

    ellipse: EllipseFit
    rim_ideal: np.ndarray


def _hole(
    centre_px: np.ndarray, radius_px: float, camera: CameraIntrinsics, sigma: float
) -> BaselineHole:
    centre = ideal_pixels(centre_px[None], camera)[0]
    cov = np.diag([sigma**2, sigma**2, sigma**2, sigma**2, np.nan])
    return BaselineHole(
        EllipseFit(centre, radius_px, radius_px, 0.0, cov, np.zeros(0)), np.zeros((0, 2))
    )


def hough_holes(
    pixels: np.ndarray, camera: CameraIntrinsics, limits: RegionLimits, settings: EdgeEnhancement
) -> list[BaselineHole]:
    """Circles of the accepted diameters found by the Hough gradient method."""
    _, g8 = grey_frames(pixels)
    x0, y0, w, h = roi_window(g8.shape, settings)
    lo, hi = limits.major_axis_px
    found = cv2.HoughCircles(
        cv2.GaussianBlur(g8[y0 : y0 + h, x0 : x0 + w], (0, 0), 1.0),
        cv2.HOUGH_GRADIENT_ALT,
        dp=1.5,
        minDist=lo,
        param1=300,
        param2=0.8,
        minRadius=int(lo / 2),
        maxRadius=int(np.ceil(hi / 2)),
    )
    if found is None:
        return []
    return [
        _hole(np.array([x + x0, y + y0]), float(r), camera, HOUGH_SIGMA_PX)
        for x, y, r in found.reshape(-1, 3)
    ]


def kmedoids(points: np.ndarray, k: int, max_iter: int = 50) -> np.ndarray:
    """Medoids (k, D) of points (N, D): PAM's greedy BUILD start (each new medoid the point
    that lowers the total distance most), then alternating assignment and medoid update
    (Voronoi iteration). BUILD, unlike a random start, does not leave two medoids in one
    cluster and none in another on well-separated clusters."""
    if len(points) < k:
        raise PatternNotFound(f"{len(points)} points cannot form {k} clusters")
    D = cdist(points, points)
    chosen = [int(np.argmin(D.sum(axis=1)))]
    nearest = D[chosen[0]].copy()
    for _ in range(1, k):
        gain = np.maximum(nearest[:, None] - D, 0).sum(axis=0)
        chosen.append(int(np.argmax(gain)))
        nearest = np.minimum(nearest, D[chosen[-1]])
    current = np.array(chosen)
    for _ in range(max_iter):
        label = np.argmin(D[:, current], axis=1)
        updated = current.copy()
        for c in range(k):
            members = np.flatnonzero(label == c)
            if len(members):
                updated[c] = members[np.argmin(D[np.ix_(members, members)].sum(axis=1))]
        if np.array_equal(updated, current):
            break
        current = updated
    return points[current]


def kmedoid_holes(
    pixels: np.ndarray,
    camera: CameraIntrinsics,
    limits: RegionLimits,
    settings: EdgeEnhancement,
    rng: np.random.Generator,
) -> list[BaselineHole]:
    """One medoid per region that passes stage 4, from a sample of all their pixels."""
    _, g8 = grey_frames(pixels)
    x0, y0, w, h = roi_window(g8.shape, settings)
    roi = g8[y0 : y0 + h, x0 : x0 + w]
    regions, _ = candidate_regions(roi, binarise(roi, limits, settings), limits, 0)
    if not regions:
        return []
    pts = []
    for r in regions:
        ys, xs = np.nonzero(r.mask)
        pts.append(np.column_stack([xs + r.window[0] + x0, ys + r.window[1] + y0]))
    every = np.vstack(pts).astype(np.float64)
    sample = every[rng.choice(len(every), min(KMEDOIDS_SAMPLE, len(every)), replace=False)]
    medoids = kmedoids(sample, len(regions))
    return [
        _hole(m, float(np.sqrt(r.area_px / np.pi)), camera, KMEDOIDS_SIGMA_PX)
        for m, r in zip(medoids, _nearest_regions(medoids, regions, (x0, y0)), strict=True)
    ]


def _nearest_regions(
    medoids: np.ndarray, regions: list[Region], offset: tuple[int, int]
) -> list[Region]:
    centres = np.array(
        [
            [r.window[0] + r.window[2] / 2 + offset[0], r.window[1] + r.window[3] / 2 + offset[1]]
            for r in regions
        ]
    )
    return [regions[int(np.argmin(np.linalg.norm(centres - m, axis=1)))] for m in medoids]


def threshold_holes(
    pixels: np.ndarray, camera: CameraIntrinsics, limits: RegionLimits, settings: EdgeEnhancement
) -> list[BaselineHole]:
    """An ellipse (cv2.fitEllipse) through the outer contour of each dark region of Otsu's
    threshold whose size lies within the limits."""
    _, g8 = grey_frames(pixels)
    x0, y0, w, h = roi_window(g8.shape, settings)
    _, dark = cv2.threshold(
        g8[y0 : y0 + h, x0 : x0 + w], 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU
    )
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    lo, hi = limits.major_axis_px
    out = []
    for contour in contours:
        if len(contour) < 5:
            continue
        (cx, cy), (d1, d2), _ = cv2.fitEllipse(contour)
        if lo <= max(d1, d2) <= hi:
            out.append(
                _hole(np.array([cx + x0, cy + y0]), (d1 + d2) / 4, camera, THRESHOLD_SIGMA_PX)
            )
    return out
