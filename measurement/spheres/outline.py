"""Sphere outlines in one view: bright round blobs found on a reduced image, then each
outline's subpixel edge points at full resolution (the logistic edge model along rays from
a coarse ellipse), with the share of the outline that is really the sphere's edge.

An outline cut by the image border, or running into another blob (a sphere in front, a
reflection), is not the sphere's silhouette there: those rays are left out and the outline's
``coverage`` says how much of it remained, so a view that saw too little is flagged instead
of fitted as a whole.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from measurement.edges import (
    LOGISTIC_TO_GAUSS_SIGMA,
    CoarseEllipse,
    fit_edge_profiles,
    refine_edge_points,
    sample_profiles,
)
from measurement.errors import DegenerateFit
from measurement.fitting import ellipse_from_conic, fit_ellipse_direct

REDUCTION = 4  # blobs are found on an image this many times smaller
MIN_RADIUS_PX = 12.0  # smaller outlines have too few edge points for a centre to 0.05 px
MAX_RADIUS_PX = 600.0
MIN_FILL = 0.8  # blob area over its fitted ellipse's: round, solid blobs only
PROFILE_HALF_PX = 8  # the first pass: the edge anywhere within 8 px of the coarse ellipse
# the second pass fits only 3 px either side: a shaded sphere darkens towards its limb on
# the side away from the light, and a long profile's logistic fit puts the half level there
# further inside (own renderer, 15-30 px radii: centre images 0.1-0.17 px off with 8 px,
# 0.006-0.05 px with 3 px)
EDGE_HALF_PX = 3
EDGE_SIGMAS = 5.0
MAX_BLUR_PX = 4.0  # an edge blurred more is no silhouette (a reflection, a plate's rim)
CLEARANCE_PX = 3.0  # a ray's profile must end this far from the border and other blobs


@dataclass(frozen=True, eq=False)
class Outline:
    """One candidate sphere outline: the coarse ellipse (pixels), the rim points (N, 2)
    refined and kept, ``coverage``: the kept share of the rays around the outline, and
    ``blocked_by``: why rays were lost ("border", "another blob", "no edge")."""

    coarse: CoarseEllipse
    points: np.ndarray
    coverage: float
    blocked_by: str


def _threshold(grey_small: np.ndarray) -> float:
    """Between the background and the bright blobs: Otsu on the reduced image's levels."""
    lo, hi = float(grey_small.min()), float(grey_small.max())
    if hi - lo <= 0:
        return hi + 1.0
    scaled = ((grey_small - lo) * (255.0 / (hi - lo))).astype(np.uint8)
    t, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return lo + t * (hi - lo) / 255.0


def find_blobs(grey: np.ndarray) -> tuple[list[CoarseEllipse], np.ndarray]:
    """Round bright blobs as coarse full-resolution ellipses, and the blob label image
    (reduced, 0: background) for the occlusion test."""
    h, w = grey.shape
    small = cv2.resize(
        grey.astype(np.float32), (w // REDUCTION, h // REDUCTION), interpolation=cv2.INTER_AREA
    )
    mask = (small > _threshold(small)).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    blobs = []
    for k in range(1, n):
        area = stats[k, cv2.CC_STAT_AREA]
        r_eq = np.sqrt(area / np.pi) * REDUCTION
        if not (MIN_RADIUS_PX <= r_eq <= MAX_RADIUS_PX):
            continue
        contours, _ = cv2.findContours(
            (labels == k).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        contour = max(contours, key=len)
        if len(contour) < 5:
            continue
        (cx, cy), (d1, d2), angle = cv2.fitEllipse(contour)
        if area < MIN_FILL * np.pi * d1 * d2 / 4:
            continue
        # the reduced image's pixel (i, j) covers full-resolution pixels i*R .. i*R + R - 1
        centre = (np.array([cx, cy]) + 0.5) * REDUCTION - 0.5
        blobs.append(
            CoarseEllipse(centre, d1 * REDUCTION / 2, d2 * REDUCTION / 2, np.deg2rad(angle))
        )
    return blobs, labels


def rays_around(coarse: CoarseEllipse) -> tuple[np.ndarray, np.ndarray]:
    """Ray angles (n,) around an outline, about one per pixel of its circumference, and
    their directions (n, 2)."""
    n_rays = int(np.clip(2 * np.pi * np.sqrt(coarse.a * coarse.b), 32, 20000))
    theta = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    return theta, np.column_stack([np.cos(theta), np.sin(theta)])


def refined(grey: np.ndarray, coarse: CoarseEllipse) -> CoarseEllipse:
    """The blob's ellipse fitted again to edges found along long profiles (a third of its
    radius either side): the threshold puts a shaded sphere's dark side well inside."""
    theta, dirs = rays_around(coarse)
    r0 = coarse.radius_at(theta)
    half = int(max(PROFILE_HALF_PX, min(coarse.a, coarse.b) / 3))
    edge = refine_edge_points(grey, coarse.centre + dirs * r0[:, None], dirs, half, recentre=False)
    ok = np.isfinite(edge.offset) & (np.abs(edge.offset) < half)
    if ok.sum() < 16:
        return coarse
    try:
        fit = fit_ellipse_direct(edge.points[ok])
        cx, cy, a, b, phi = ellipse_from_conic(fit.coefficients)
    except DegenerateFit:
        return coarse
    centre = fit.origin + fit.scale * np.array([cx, cy])
    return CoarseEllipse(centre, fit.scale * a, fit.scale * b, phi)


def rim(grey: np.ndarray, coarse: CoarseEllipse) -> tuple[np.ndarray, np.ndarray]:
    """Subpixel rim points (n, 2) on the rays around ``coarse`` and which are valid: the
    edge found within PROFILE_HALF_PX, then fitted EDGE_HALF_PX either side of it; moved
    out by sigma^2 / (2 r), where a blurred disc's half level lies inside its edge.

    A point is valid where its fit converged inside the window with a step from bright to
    dark of more than EDGE_SIGMAS times the fit's residual noise (the paper's 5 sigma edge
    response test): a shaded sphere's edge away from the light has a third of the lit
    side's contrast, and is as much its edge."""
    theta, dirs = rays_around(coarse)
    r0 = coarse.radius_at(theta)
    start = coarse.centre + dirs * r0[:, None]
    first = refine_edge_points(grey, start, dirs, PROFILE_HALF_PX, recentre=False)
    found = np.isfinite(first.offset) & (np.abs(first.offset) < PROFILE_HALF_PX)
    moved = r0 + np.where(found, first.offset, 0.0)
    offsets = np.arange(-EDGE_HALF_PX, EDGE_HALF_PX + 1, dtype=np.float64)
    origins = coarse.centre + dirs * moved[:, None]
    fits = fit_edge_profiles(sample_profiles(grey, origins, dirs, offsets), offsets)
    r = moved + fits.position
    sigma = fits.width * LOGISTIC_TO_GAUSS_SIGMA
    points = coarse.centre + dirs * (r + sigma**2 / (2 * r))[:, None]
    with np.errstate(invalid="ignore"):
        ok = (
            found
            & fits.converged
            & (np.abs(fits.position) < EDGE_HALF_PX)
            & (-fits.contrast > EDGE_SIGMAS * np.maximum(fits.residual_rms, 1e-9))
            & (fits.width > 0)
            & (sigma < MAX_BLUR_PX)
        )
    return points, ok


def _blocked(
    coarse: CoarseEllipse, own: int, labels: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """For the rays around the outline (rays_around): cut by the border, running into
    another blob, sampled where each ray's profile ends outside the outline."""
    theta, dirs = rays_around(coarse)
    n_rays = len(theta)
    r = coarse.radius_at(theta)
    reach = PROFILE_HALF_PX + CLEARANCE_PX
    outer = coarse.centre + dirs * (r + reach)[:, None]
    inner = coarse.centre + dirs * np.maximum(r - reach, 0)[:, None]
    h, w = shape
    border = np.zeros(n_rays, bool)
    for p in (outer, inner):
        border |= (p[:, 0] < 0) | (p[:, 1] < 0) | (p[:, 0] > w - 1) | (p[:, 1] > h - 1)
    other = np.zeros(n_rays, bool)
    for frac in (0.35, 0.7, 1.0):  # along the outer half of the profile
        p = coarse.centre + dirs * (r + frac * reach)[:, None]
        ij = np.clip(
            np.round((p + 0.5) / REDUCTION - 0.5).astype(int),
            0,
            [labels.shape[1] - 1, labels.shape[0] - 1],
        )
        lab = labels[ij[:, 1], ij[:, 0]]
        other |= (lab != 0) & (lab != own)
    return border, other


def outlines(grey: np.ndarray) -> list[Outline]:
    """Every round bright blob's outline in a view (H, W) float grey."""
    blobs, labels = find_blobs(grey)
    found = []
    for coarse in blobs:
        ij = np.round((coarse.centre + 0.5) / REDUCTION - 0.5).astype(int)
        ij = np.clip(ij, 0, [labels.shape[1] - 1, labels.shape[0] - 1])
        own = int(labels[ij[1], ij[0]])
        coarse = refined(grey, coarse)
        border, other = _blocked(coarse, own, labels, grey.shape)
        points, valid = rim(grey, coarse)
        keep = valid & ~border & ~other
        lost = {
            "border": int(border.sum()),
            "another blob": int((other & ~border).sum()),
            "no edge": int((~valid & ~border & ~other).sum()),
        }
        worst = max(lost, key=lambda k: lost[k])
        found.append(
            Outline(coarse, points[keep], float(keep.mean()), worst if lost[worst] else "")
        )
    return found
