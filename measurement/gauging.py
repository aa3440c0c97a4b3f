"""Dimensions between fitted edges on a measuring plane, with their fit uncertainty.

Edges are lines and circles fitted to edge points in millimetres of the plane frame. A
dimension is a function of the edges' parameters; its standard uncertainty from the fits
comes from the edges' covariances through a numerical gradient (edges fitted to disjoint
point sets are independent).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal, overload

import numpy as np
from scipy.signal import lfilter

from measurement.consistency import correlation_factor
from measurement.errors import InvalidInput
from measurement.fitting import fit_circle, fit_line, fit_rejecting_outliers

DimensionKind = Literal[
    "distance", "angle", "diameter", "radius", "centre_x", "centre_y", "roundness", "straightness"
]
ROUND_KINDS = ("diameter", "radius", "centre_x", "centre_y", "roundness")
FORM_KINDS = ("roundness", "straightness")
OUTLIER_SIGMAS = 4.0


@dataclass(frozen=True, eq=False)
class Line:
    """Points ``point + s * direction`` (mm); ``residuals`` (N,) of the inliers it was fitted to."""

    point: np.ndarray
    direction: np.ndarray
    covariance: np.ndarray  # (2, 2): (angle rad, offset mm along the normal at ``point``)
    residuals: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        return np.array([-self.direction[1], self.direction[0]])

    def moved(self, j: int, h: float) -> "Line":
        """The line with parameter j (0: angle about ``point``, 1: normal offset) moved by h."""
        if j == 0:
            c, s = np.cos(h), np.sin(h)
            d = np.array(
                [
                    c * self.direction[0] - s * self.direction[1],
                    s * self.direction[0] + c * self.direction[1],
                ]
            )
            return Line(self.point, d, self.covariance, self.residuals)
        return Line(self.point + h * self.normal, self.direction, self.covariance, self.residuals)


@dataclass(frozen=True, eq=False)
class Circle:
    centre: np.ndarray  # (2,) mm
    radius: float
    covariance: np.ndarray  # (3, 3): (cx, cy, r)
    residuals: np.ndarray

    def moved(self, j: int, h: float) -> "Circle":
        p = np.array([*self.centre, self.radius])
        p[j] += h
        return Circle(p[:2], float(p[2]), self.covariance, self.residuals)


Edge = Line | Circle


@overload
def fit_edge(points_mm: np.ndarray, shape: Literal["line"]) -> tuple[Line, np.ndarray]: ...
@overload
def fit_edge(points_mm: np.ndarray, shape: Literal["circle"]) -> tuple[Circle, np.ndarray]: ...
@overload
def fit_edge(
    points_mm: np.ndarray, shape: Literal["line", "circle"]
) -> tuple[Edge, np.ndarray]: ...
def fit_edge(points_mm: np.ndarray, shape: Literal["line", "circle"]) -> tuple[Edge, np.ndarray]:
    """Fit ``shape`` to points (N, 2) mm, rejecting points beyond 4 robust sigmas of the fit;
    every round judges all points against the current fit, so good points dropped by an early,
    outlier-pulled fit come back. Returns the edge and the inlier mask (N,)."""
    edge, keep = fit_rejecting_outliers(
        points_mm, lambda p: _fit(p, shape), _distances, sigmas=OUTLIER_SIGMAS
    )
    return _with_correlated_residuals(edge, points_mm[keep]), keep


def _with_correlated_residuals(edge: Edge, points: np.ndarray) -> Edge:
    """The edge with its covariance scaled for residuals correlated along it
    (measurement.consistency.correlation_factor, in order along the edge)."""
    if isinstance(edge, Line):
        order = np.argsort((points - edge.point) @ edge.direction)
    else:
        d = points - edge.centre
        order = np.argsort(np.arctan2(d[:, 1], d[:, 0]))
    factor = correlation_factor(_distances(edge, points)[order])
    return replace(edge, covariance=edge.covariance * factor)


def _distances(edge: Edge, points: np.ndarray) -> np.ndarray:
    """Signed distances (N,) of points (N, 2) from the edge."""
    if isinstance(edge, Line):
        return (points - edge.point) @ edge.normal
    return np.linalg.norm(points - edge.centre, axis=1) - edge.radius


def _fit(points: np.ndarray, shape: str) -> Edge:
    if shape == "line":
        f = fit_line(points)
        return Line(f.point, f.direction, f.covariance, f.residuals)
    c = fit_circle(points)
    return Circle(c.centre, c.radius, c.covariance, c.residuals)


def with_position_floor(edge: Edge, std_mm: float) -> Edge:
    """The edge with an independent position uncertainty ``std_mm`` added (a line's offset
    along its normal, a circle's radius): systematic edge errors that no residual shows."""
    cov = edge.covariance.copy()
    k = 1 if isinstance(edge, Line) else 2
    cov[k, k] += std_mm**2
    return replace(edge, covariance=cov)


def oriented(line: Line, axis: np.ndarray) -> Line:
    """The same line with its direction turned to within 90 degrees of ``axis`` (2,)."""
    if line.direction @ axis >= 0:
        return line
    return Line(line.point, -line.direction, line.covariance, line.residuals)


def _point_line(p: np.ndarray, line: Line) -> float:
    return abs(float((p - line.point) @ line.normal))


def dimension(kind: DimensionKind, edges: Sequence[Edge]) -> float:
    """The value of a dimension (mm, or degrees for ``angle``) of the edges it names.

    distance: between two lines, the mean of each centre point's distance to the other line
    (exact for parallel edges, symmetric otherwise); to or between circles, from the centres.
    angle: from the first line's direction to the second's, 0..180 degrees (the directions are
    oriented by their regions). Form (roundness, straightness): peak-to-valley of the
    residuals about the least-squares fit.
    """
    if kind == "distance":
        a, b = edges
        if isinstance(a, Line) and isinstance(b, Line):
            return 0.5 * (_point_line(a.point, b) + _point_line(b.point, a))
        if isinstance(a, Line) and isinstance(b, Circle):
            return _point_line(b.centre, a)
        if isinstance(a, Circle) and isinstance(b, Line):
            return _point_line(a.centre, b)
        if isinstance(a, Circle) and isinstance(b, Circle):
            return float(np.linalg.norm(a.centre - b.centre))
    if kind == "angle":
        a, b = edges
        if not (isinstance(a, Line) and isinstance(b, Line)):
            raise InvalidInput("an angle is measured between two lines")
        cross = a.direction[0] * b.direction[1] - a.direction[1] * b.direction[0]
        deg = float(np.degrees(np.arctan2(cross, a.direction @ b.direction)))
        return deg % 180.0
    (c,) = edges
    if kind in ("roundness", "straightness"):
        return float(c.residuals.max() - c.residuals.min())
    if not isinstance(c, Circle):
        raise InvalidInput(f"{kind} is measured on a circle")
    return {
        "diameter": 2 * c.radius,
        "radius": c.radius,
        "centre_x": float(c.centre[0]),
        "centre_y": float(c.centre[1]),
    }[kind]


def fit_uncertainty(kind: DimensionKind, edges: Sequence[Edge]) -> float:
    """Standard uncertainty of a dimension from the edges' fit covariances.

    For form, the peak-to-valley of residuals is not a smooth function of the fit: its
    uncertainty is taken as that of a difference of two edge points, sqrt(2) x residual RMS.
    """
    if kind in ("roundness", "straightness"):
        (e,) = edges
        return float(np.sqrt(2.0 * np.mean(e.residuals**2)))
    var = 0.0
    for i, e in enumerate(edges):

        def moved_value(moved: Edge, i: int = i) -> float:
            return dimension(kind, [*edges[:i], moved, *edges[i + 1 :]])

        g = _gradient(moved_value, e)
        var += float(g @ e.covariance @ g)
    return float(np.sqrt(var))


def _gradient(value: Callable[[Edge], float], e: Edge) -> np.ndarray:
    steps = np.sqrt(np.maximum(np.diag(e.covariance), 1e-16))
    return np.array(
        [(value(e.moved(j, h)) - value(e.moved(j, -h))) / (2 * h) for j, h in enumerate(steps)]
    )


def check_dimension(kind: DimensionKind, shapes: Sequence[str]) -> None:
    """InvalidInput unless ``shapes`` (the regions' edge shapes) suit a dimension of ``kind``."""
    need: dict[str, tuple[tuple[str, ...], ...]] = {
        "distance": (
            ("line", "line"),
            ("line", "circle"),
            ("circle", "line"),
            ("circle", "circle"),
        ),
        "angle": (("line", "line"),),
        "straightness": (("line",),),
        **{k: (("circle",),) for k in ROUND_KINDS},
    }
    if tuple(shapes) not in need[kind]:
        options = " or ".join("+".join(s) for s in need[kind])
        raise InvalidInput(
            f"a {kind} needs regions with edges {options}, got {'+'.join(shapes) or 'none'}"
        )


# ISO 16610-21's Gaussian profile filter: weights exp(-pi (x / (alpha lc))^2), alpha =
# sqrt(ln 2 / pi), a Gaussian of sigma = alpha lc / sqrt(2 pi) for a cut-off wavelength lc
GAUSSIAN_SIGMA_PER_CUTOFF = float(np.sqrt(np.log(2) / np.pi) / np.sqrt(2 * np.pi))
NOISE_DRAWS = 200
FORM_POINTS = 1500  # longer edges are averaged down to this many points for their form


@dataclass(frozen=True)
class FormError:
    """A form error (roundness, straightness) of an edge, mm.

    value: the peak-to-valley of the filtered profile with the noise's share taken off in
    quadrature (sqrt(PV^2 - noise_pv^2), 0 where the noise explains it all); uncertainty:
    how far that estimate spreads for a part whose form hides in the noise, and the spread
    of the noise's PV; filtered_pv: the filtered profile's PV as measured; noise_pv: the mean
    PV the edge's noise alone gives through the same filter.
    """

    value: float
    uncertainty: float
    filtered_pv: float
    noise_pv: float


def edge_noise(residuals: np.ndarray) -> tuple[float, float]:
    """(sigma, rho) of AR(1) noise along an edge from its residuals (N,) in order, from the
    first and second differences, which a smooth form hardly touches: var(r[i+1] - r[i]) =
    2 sigma^2 (1 - rho), var(r[i+2] - r[i]) = 2 sigma^2 (1 - rho^2)."""
    d1 = np.var(np.diff(residuals))
    d2 = np.var(residuals[2:] - residuals[:-2])
    rho = float(np.clip(d2 / max(d1, 1e-300) - 1.0, 0.0, 0.95))
    return float(np.sqrt(d1 / (2 * (1 - rho)))), rho


def _gaussian_smoother(
    where: np.ndarray, sigma: float, period: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """A banded Gaussian smoother over points at sorted positions ``where`` (N,): for each
    point, the indices (N, W) of its neighbours within 4 sigma (periodic positions wrap)
    and their normalised weights (N, W); -1 pads short rows (weight 0). O(N W) memory."""
    n = len(where)
    if period is not None:  # a copy of the positions a period either side
        ext = np.concatenate([where - period, where, where + period])
        idx = np.tile(np.arange(n), 3)
    else:
        ext, idx = where, np.arange(n)
    lo = np.searchsorted(ext, where - 4 * sigma)
    hi = np.searchsorted(ext, where + 4 * sigma, side="right")
    width = int(np.max(hi - lo))
    cols = lo[:, None] + np.arange(width)[None, :]
    ok = cols < hi[:, None]
    cols = np.minimum(cols, len(ext) - 1)
    weights = np.where(ok, np.exp(-0.5 * ((ext[cols] - where[:, None]) / sigma) ** 2), 0.0)
    weights /= weights.sum(axis=1, keepdims=True)
    return np.where(ok, idx[cols], -1), weights


def form_error(edge: Edge, points: np.ndarray, cutoff: float) -> FormError:
    """The form error of ``edge`` from the inlier points (N, 2) mm it was fitted to.

    The residuals about the least-squares fit, in order along the edge, are low-passed by
    the Gaussian profile filter (ISO 12181-2 for roundness, ``cutoff`` in undulations per
    revolution; ISO 12780-2 for straightness, ``cutoff`` the wavelength in mm), which leaves
    the form and the noise's long waves. A min-max of noise is positive however perfect the
    part: the edge's noise (edge_noise) is drawn NOISE_DRAWS times (seeded), filtered alike,
    and its mean PV taken off in quadrature; the draws also give the uncertainty.
    """
    if isinstance(edge, Line):
        where = (points - edge.point) @ edge.direction
        sigma, period = GAUSSIAN_SIGMA_PER_CUTOFF * cutoff, None
    else:
        d = points - edge.centre
        where = np.arctan2(d[:, 1], d[:, 0])
        sigma, period = GAUSSIAN_SIGMA_PER_CUTOFF * 2 * np.pi / cutoff, 2 * np.pi  # rad
    order = np.argsort(where)
    where = where[order]
    residuals = _distances(edge, points)[order]
    if len(where) > FORM_POINTS:  # neighbours averaged: the filter is far wider than them
        chunks = np.array_split(np.arange(len(where)), FORM_POINTS)
        where = np.array([where[c].mean() for c in chunks])
        residuals = np.array([residuals[c].mean() for c in chunks])
    cols, weights = _gaussian_smoother(where, sigma, period)

    def smooth(r: np.ndarray) -> np.ndarray:  # (..., N) -> (..., N)
        return np.sum(np.take(r, np.maximum(cols, 0), axis=-1) * weights, axis=-1)

    filtered_pv = float(np.ptp(smooth(residuals)))
    level, rho = edge_noise(residuals)
    rng = np.random.default_rng(len(points))
    white = rng.normal(0.0, level * np.sqrt(1 - rho**2), (NOISE_DRAWS, len(where)))
    white[:, 0] /= np.sqrt(1 - rho**2)  # the series starts stationary
    noise = lfilter([1.0], [1.0, -rho], white, axis=1)  # AR(1): n[i] = rho n[i-1] + e[i]
    pv = np.array([np.ptp(smooth(draw)) for draw in noise])
    noise_pv = float(pv.mean())
    value = float(np.sqrt(max(filtered_pv**2 - noise_pv**2, 0.0)))
    # what the estimate reads for a perfect part, about zero
    perfect = np.sqrt(np.maximum(pv**2 - noise_pv**2, 0.0))
    u = float(np.hypot(np.sqrt(np.mean(perfect**2)), pv.std()))
    return FormError(value, u, filtered_pv, noise_pv)
