"""Dimensions between fitted edges on a measuring plane, with their fit uncertainty.

Edges are lines and circles fitted to edge points in millimetres of the plane frame. A
dimension is a function of the edges' parameters; its standard uncertainty from the fits
comes from the edges' covariances through a numerical gradient (edges fitted to disjoint
point sets are independent).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from measurement.errors import InvalidInput
from measurement.fitting import fit_circle, fit_line, fit_rejecting_outliers

DimensionKind = Literal[
    "distance", "angle", "diameter", "radius", "centre_x", "centre_y", "roundness", "straightness"
]
ROUND_KINDS = ("diameter", "radius", "centre_x", "centre_y", "roundness")
OUTLIER_SIGMAS = 4.0


@dataclass(frozen=True)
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


@dataclass(frozen=True)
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


def fit_edge(points_mm: np.ndarray, shape: Literal["line", "circle"]) -> tuple[Edge, np.ndarray]:
    """Fit ``shape`` to points (N, 2) mm, rejecting points beyond 4 robust sigmas of the fit;
    every round judges all points against the current fit, so good points dropped by an early,
    outlier-pulled fit come back. Returns the edge and the inlier mask (N,)."""
    edge, keep = fit_rejecting_outliers(
        points_mm, lambda p: _fit(p, shape), _distances, sigmas=OUTLIER_SIGMAS
    )
    return _with_correlated_residuals(edge, points_mm[keep]), keep


def _with_correlated_residuals(edge: Edge, points: np.ndarray) -> Edge:
    """The edge with its covariance scaled by (1 + rho) / (1 - rho), rho the lag-1
    autocorrelation of the residuals in order along the edge.

    The fit's covariance assumes independent points; neighbouring edge points share pixels,
    blur and the pixel grid's phase, so their errors are correlated along the edge and the
    effective number of points is smaller (AR(1) approximation; never scaled below 1).
    """
    if isinstance(edge, Line):
        order = np.argsort((points - edge.point) @ edge.direction)
    else:
        d = points - edge.centre
        order = np.argsort(np.arctan2(d[:, 1], d[:, 0]))
    r = _distances(edge, points)[order]
    r = r - r.mean()
    rho = float(np.clip((r[1:] @ r[:-1]) / max(float(r @ r), 1e-300), 0.0, 0.9))
    return replace(edge, covariance=edge.covariance * (1 + rho) / (1 - rho))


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
        if isinstance(a, Line) or isinstance(b, Line):
            line, circle = (a, b) if isinstance(a, Line) else (b, a)
            return _point_line(circle.centre, line)  # type: ignore[union-attr, arg-type]
        return float(np.linalg.norm(a.centre - b.centre))  # type: ignore[union-attr]
    if kind == "angle":
        a, b = edges
        cross = a.direction[0] * b.direction[1] - a.direction[1] * b.direction[0]  # type: ignore[union-attr]
        deg = float(np.degrees(np.arctan2(cross, a.direction @ b.direction)))  # type: ignore[union-attr]
        return deg % 180.0
    (e,) = edges
    if kind in ("roundness", "straightness"):
        return float(e.residuals.max() - e.residuals.min())
    c: Circle = e  # type: ignore[assignment]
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
        g = _gradient(lambda moved, i=i: dimension(kind, [*edges[:i], moved, *edges[i + 1 :]]), e)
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
