"""The flange's coloured interface ring in one frame: an HSV colour mask, the ring's component
found as an annulus (its outer and inner contour, each an ellipse), and thresholds proposed
from a point or box a person marked on the ring.

The annulus is found from the component's boundary pixels, not from its topology, so that a
ring the loading arm crosses (a C, not an O) is still found: the outer ellipse is the one
most of the convex hull's vertices lie on (RANSAC, hypotheses from the hull), the inner the
one the remaining boundary pixels mostly lie on. Each must be seen over half its
circumference, concentric with the other, and the mask must leave the inner one's inside
empty (a ring-coloured plate or disk nearby is no annulus).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from measurement.errors import DegenerateFit, MeasurementError
from measurement.fitting import (
    Conic,
    EllipseFit,
    ellipse_from_conic,
    fit_ellipse_direct,
    fit_rejecting_outliers,
)

MIN_AREA_PX = 150
MIN_ARC = 0.5  # of each contour's circumference that must be seen
ARC_BINS = 72
INLIER_PX = 1.5  # a boundary pixel lies on an ellipse within this distance


class RingRefused(MeasurementError):
    """The frame shows no usable ring; ``code`` says why (no_ring, not_annulus, clipped)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class HsvRange:
    """Colours with OpenCV's HSV (hue 0-179, saturation and value 0-255) between lower and
    upper; a lower hue above the upper wraps through red (170..10)."""

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]

    def mask(self, bgr: np.ndarray) -> np.ndarray:
        """(H, W) uint8, 255 where a pixel's colour is in range."""
        hsv = cv2.cvtColor(eight_bit(bgr), cv2.COLOR_BGR2HSV)
        (h0, s0, v0), (h1, s1, v1) = self.lower, self.upper
        if h0 <= h1:
            return cv2.inRange(hsv, np.array([h0, s0, v0]), np.array([h1, s1, v1]))
        low = cv2.inRange(hsv, np.array([h0, s0, v0]), np.array([179, s1, v1]))
        high = cv2.inRange(hsv, np.array([0, s0, v0]), np.array([h1, s1, v1]))
        return np.asarray(cv2.bitwise_or(low, high))


def eight_bit(bgr: np.ndarray) -> np.ndarray:
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise MeasurementError("the flange is found by its colour: give colour (BGR) frames")
    if bgr.dtype == np.uint8:
        return bgr
    return (bgr.astype(np.float64) * (255.0 / 65535.0)).round().astype(np.uint8)


@dataclass(frozen=True, eq=False)
class Ellipse:
    """Pixel ellipse: centre (2,), semi-axes a >= b, major-axis angle (rad)."""

    centre: np.ndarray
    a: float
    b: float
    angle: float

    def points(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) points at parameters t (rad) and (N, 2) unit outward normals."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        local = np.column_stack([self.a * np.cos(t), self.b * np.sin(t)])
        normal = np.column_stack([self.b * np.cos(t), self.a * np.sin(t)])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + self.centre, normal @ rot.T

    @classmethod
    def of_fit(cls, fit: EllipseFit) -> "Ellipse":
        return cls(fit.centre, fit.a, fit.b, fit.angle)

    def _local(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 2) in the ellipse's frame (major axis along x)."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        return (points - self.centre) @ np.array([[c, -s], [s, c]])

    def parameter_of(self, points: np.ndarray) -> np.ndarray:
        """The parameter t (N,) of the ellipse point in the direction of each point (N, 2)."""
        u = self._local(points)
        return np.arctan2(u[:, 1] / self.b, u[:, 0] / self.a)

    def inside(self, points: np.ndarray, scale: float = 1.0) -> np.ndarray:
        u = self._local(points)
        return (u[:, 0] / (self.a * scale)) ** 2 + (u[:, 1] / (self.b * scale)) ** 2 < 1

    @classmethod
    def of_conic(cls, conic: Conic) -> "Ellipse":
        cx, cy, a, b, angle = ellipse_from_conic(conic.coefficients)
        return cls(
            np.array([cx, cy]) * conic.scale + conic.origin, a * conic.scale, b * conic.scale, angle
        )


@dataclass(frozen=True, eq=False)
class RingBlob:
    """The ring in one frame: its mask (H, W) bool, the outer and inner contours' coarse
    ellipses, and the parameters (rad) at which each contour was seen (ARC_BINS bins)."""

    mask: np.ndarray
    outer: Ellipse
    inner: Ellipse
    outer_seen: np.ndarray
    inner_seen: np.ndarray


def _seen(ellipse: Ellipse, points: np.ndarray) -> np.ndarray:
    """(ARC_BINS,) bool: the bins of the ellipse's parameter that points fall in."""
    t = ellipse.parameter_of(points)
    bins = ((t + np.pi) / (2 * np.pi) * ARC_BINS).astype(int) % ARC_BINS
    return np.bincount(bins, minlength=ARC_BINS) > 0


def _ellipse_ransac(
    points: np.ndarray, hypotheses: np.ndarray, rng: np.random.Generator, rounds: int
) -> tuple[Ellipse, np.ndarray] | None:
    """The ellipse through 5 of ``hypotheses`` (M, 2) most of ``points`` (N, 2) lie on, refined
    on its inliers; None where no hypothesis gives an ellipse."""
    best: np.ndarray | None = None
    scored = points[::2]  # every other boundary pixel scores a hypothesis as well
    for _ in range(rounds):
        try:
            conic = fit_ellipse_direct(hypotheses[rng.choice(len(hypotheses), 5, replace=False)])
        except (DegenerateFit, np.linalg.LinAlgError):
            continue
        inliers = np.abs(conic.distances(scored)) < INLIER_PX
        if best is None or inliers.sum() > best.sum():
            best = inliers
    if best is None or best.sum() < 5:
        return None
    try:
        conic, _ = fit_rejecting_outliers(
            scored[best], fit_ellipse_direct, lambda m, p: m.distances(p)
        )
        ellipse = Ellipse.of_conic(conic)
    except (DegenerateFit, np.linalg.LinAlgError):
        return None
    on = np.abs(conic.distances(points)) < INLIER_PX
    return ellipse, on


def _annulus(
    component: np.ndarray, offset: np.ndarray, rng: np.random.Generator
) -> tuple[Ellipse, Ellipse, np.ndarray, np.ndarray] | str:
    """The outer and inner ellipse of a component (a crop of the mask, bool), in frame pixels
    (the crop starts at ``offset``) with the bins each was seen in; or why it is no annulus."""
    contours, _ = cv2.findContours(component.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    boundary = np.vstack([c.reshape(-1, 2) for c in contours]).astype(np.float64)
    hull = cv2.convexHull(boundary.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if len(hull) < 5:
        return "its outline is too small to be a ring"
    # the hull's vertices lie on the outer contour (but a chord's two ends): few rounds do
    found = _ellipse_ransac(boundary, hull, rng, 12)
    if found is None:
        return "its outline is no ellipse"
    outer, on_outer = found
    rest = boundary[~on_outer & outer.inside(boundary)]
    if len(rest) < 10:
        return "it has no inner contour (a solid patch, not a ring)"
    found = _ellipse_ransac(rest, rest, rng, 20)
    if found is None:
        return "its inner outline is no ellipse"
    inner, on_inner = found
    outer_seen = _seen(outer, boundary[on_outer])
    inner_seen = _seen(inner, rest[on_inner])
    ratio = inner.a / outer.a
    if not (0.3 < ratio < 0.98) or np.linalg.norm(inner.centre - outer.centre) > 0.3 * outer.b:
        return "its inner and outer outlines are not concentric ellipses"
    if outer_seen.mean() < MIN_ARC or inner_seen.mean() < MIN_ARC:
        return (
            f"only {100 * min(outer_seen.mean(), inner_seen.mean()):.0f} % of its outline is "
            f"an ellipse ({100 * MIN_ARC:.0f} % needed)"
        )
    ys, xs = np.nonzero(component)
    pixels = np.column_stack([xs, ys]).astype(np.float64)
    hole = inner.inside(pixels, 0.9).sum() / (np.pi * inner.a * inner.b * 0.81)
    if hole > 0.2:
        return f"its inside is {100 * hole:.0f} % ring-coloured (a disk, not a ring)"
    shift = offset.astype(np.float64)
    return (
        Ellipse(outer.centre + shift, outer.a, outer.b, outer.angle),
        Ellipse(inner.centre + shift, inner.a, inner.b, inner.angle),
        outer_seen,
        inner_seen,
    )


def find_ring(bgr: np.ndarray, colours: HsvRange, candidates: int = 4) -> RingBlob:
    """The ring in a BGR frame; RingRefused with the reason where the frame shows none, no
    annulus, or a ring the image border cuts."""
    mask = colours.mask(bgr)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    order = [k for k in np.argsort(-stats[:, cv2.CC_STAT_AREA]) if k != 0]
    order = [k for k in order if stats[k, cv2.CC_STAT_AREA] >= MIN_AREA_PX][:candidates]
    if not order:
        raise RingRefused(
            "no_ring",
            f"no ring found: no patch of the ring's colour ({MIN_AREA_PX} px or more); check "
            "the recipe's colour thresholds (propose-thresholds) and the lighting",
        )
    rng = np.random.default_rng(0)  # the same frame gives the same ring
    reasons, at_border = [], []
    H, W = mask.shape
    for k in order:
        x, y, w, h = stats[k, :4]
        crop = labels[y : y + h, x : x + w] == k
        found = _annulus(crop, np.array([x, y]), rng)
        if isinstance(found, str):
            reasons.append(f"{w}x{h} px patch at ({x}, {y}): {found}")
            if x <= 1 or y <= 1 or x + w >= W - 1 or y + h >= H - 1:
                at_border.append((x + w / 2, y + h / 2))
            continue
        outer, inner, outer_seen, inner_seen = found
        corners = outer.points(np.linspace(0, 2 * np.pi, 64, endpoint=False))[0]
        if (corners.min(axis=0) < 2).any() or (corners.max(axis=0) > [W - 3, H - 3]).any():
            raise _clipped(outer.centre)
        return RingBlob(labels == k, outer, inner, outer_seen, inner_seen)
    if at_border:  # no annulus, and a patch the border cuts: most likely the ring, cut
        raise _clipped(np.array(at_border[0], dtype=float))
    raise RingRefused(
        "not_annulus",
        "the ring-coloured mask is not an annulus: " + "; ".join(reasons),
    )


def _clipped(at: np.ndarray) -> RingRefused:
    return RingRefused(
        "clipped",
        f"the ring at ({at[0]:.0f}, {at[1]:.0f}) px is cut by the image border: aim the "
        "cameras so that the whole ring is in both frames",
    )


@dataclass(frozen=True, eq=False)
class Proposal:
    """Thresholds proposed from the pixels a person marked, and how much of the frame they
    select (the component marked, and all of the mask)."""

    colours: HsvRange
    mask: np.ndarray
    marked_area_px: int
    mask_area_px: int


def propose_thresholds(bgr: np.ndarray, box: tuple[int, int, int, int]) -> Proposal:
    """HSV thresholds for the colour in ``box`` (x0, y0, x1, y1, inclusive pixels; a point:
    x0 = x1, y0 = y1, widened to 9 x 9): the hue's median +- 3 robust deviations (8 at least),
    saturation and value down to 60 % of their 5th percentile."""
    img = eight_bit(bgr)
    H, W = img.shape[:2]
    x0, y0, x1, y1 = box
    if x0 == x1 and y0 == y1:
        x0, y0, x1, y1 = x0 - 4, y0 - 4, x1 + 4, y1 + 4
    x0, x1 = max(0, min(x0, x1)), min(W - 1, max(x0, x1))
    y0, y1 = max(0, min(y0, y1)), min(H - 1, max(y0, y1))
    if x0 > x1 or y0 > y1:
        raise MeasurementError(f"the marked box lies outside the {W}x{H} image")
    hsv = cv2.cvtColor(img[y0 : y1 + 1, x0 : x1 + 1], cv2.COLOR_BGR2HSV).reshape(-1, 3)
    hue = hsv[:, 0].astype(np.float64) * (np.pi / 90.0)  # hue on a circle
    centre = np.arctan2(np.sin(hue).mean(), np.cos(hue).mean())
    offset = np.angle(np.exp(1j * (hue - centre))) * (90.0 / np.pi)
    spread = np.clip(3 * 1.4826 * float(np.median(np.abs(offset - np.median(offset)))), 8.0, 45.0)
    h_mid = (centre * 90.0 / np.pi + float(np.median(offset))) % 180
    if np.percentile(hsv[:, 1], 5) < 40:
        raise MeasurementError(
            "the marked pixels are grey (saturation under 40): mark the coloured ring itself"
        )
    s_low = int(0.6 * np.percentile(hsv[:, 1], 5))
    v_low = int(0.6 * np.percentile(hsv[:, 2], 5))
    colours = HsvRange(
        (round(h_mid - spread) % 180, s_low, v_low),
        (round(h_mid + spread) % 180, 255, 255),
    )
    mask = colours.mask(img) > 0
    _, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    marked = labels[y0 : y1 + 1, x0 : x1 + 1]
    ids = np.unique(marked[marked > 0])
    return Proposal(colours, mask, int(np.isin(labels, ids).sum()), int(mask.sum()))
