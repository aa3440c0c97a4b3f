"""Geometric fits that return parameters, residual RMS and parameter covariance."""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from measurement.errors import DegenerateFit, NotConverged


@dataclass(frozen=True)
class CircleFit:
    """A circle fitted to N points, in the points' own units and frame.

    centre: (2,); radius: float; covariance: (3, 3) of (cx, cy, r) from the residual scatter;
    residuals: (N,) signed radial distances (outside positive).
    """

    centre: np.ndarray
    radius: float
    covariance: np.ndarray
    residuals: np.ndarray

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))


def _centred_scaled(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Points p (N, D) -> (q, mean, scale) with q = (p - mean) / scale of unit RMS radius."""
    mean = p.mean(axis=0)
    scale = float(np.sqrt(((p - mean) ** 2).sum(axis=1).mean()))
    if scale == 0:
        raise DegenerateFit("all points coincide")
    return (p - mean) / scale, mean, scale


ResidualsAndJacobian = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray] | None]


def _levenberg_marquardt(
    fun: ResidualsAndJacobian, params: np.ndarray, max_iter: int, tol: float, shape: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimise |res(params)|^2 from params (P,); fun returns (res (N,), J (N, P)), or None
    where the parameters leave the model's domain (the step is then refused).

    Returns the parameters, residuals and Jacobian at the minimum. Starts close to
    Gauss-Newton (small Marquardt damping, shrunk after every accepted step); stops when a
    step's largest component is below tol, NotConverged after max_iter trials.
    """
    start = fun(params)
    if start is None:
        raise DegenerateFit(f"the algebraic {shape} start lies outside the model")
    res, J = start
    lam = 1e-3
    for _ in range(max_iter):
        damping = np.sqrt(lam * np.diag(J.T @ J))
        step, *_ = np.linalg.lstsq(
            np.vstack([J, np.diag(damping)]), np.r_[-res, np.zeros(len(params))], rcond=None
        )
        if np.abs(step).max() < tol:
            return params, res, J
        trial = fun(params + step)
        if trial is not None and trial[0] @ trial[0] <= res @ res:
            params, (res, J) = params + step, trial
            lam *= 0.1
        else:
            lam *= 10.0
    raise NotConverged(f"geometric {shape} fit did not converge in {max_iter} iterations")


def _covariance(res: np.ndarray, J: np.ndarray, short: str) -> np.ndarray:
    """(P, P) parameter covariance sigma^2 (J^T J)^-1, sigma^2 from residuals (N,).

    Raises DegenerateFit(short) where J^T J is too ill-conditioned to invert.
    """
    JTJ = J.T @ J
    if np.linalg.cond(JTJ) > 1e12:
        raise DegenerateFit(short)
    return (res @ res / max(len(res) - J.shape[1], 1)) * np.linalg.inv(JTJ)


def _fit_round(
    p: np.ndarray, shape: str, flat: str, short: str, max_iter: int, tol: float
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Circle (D = 2) or sphere (D = 3) through points p (N, D): the algebraic (Kasa) solve on
    centred, scaled data, then Levenberg-Marquardt on orthogonal distances.

    Returns centre (D,), radius, covariance (D + 1, D + 1) of (centre, radius) from the
    residual scatter, and the signed radial residuals (N,). ``flat``/``short`` name the
    degenerate cases in the DegenerateFit messages.
    """
    dim = p.shape[1]
    if len(p) < dim + 2:
        raise DegenerateFit(f"a {shape} fit needs at least {dim + 2} points, got {len(p)}")
    q, mean, scale = _centred_scaled(p)
    # |x|^2 + a . x + b = 0, linear in (a, b)
    A = np.column_stack([q, np.ones(len(q))])
    sol, _, rank, sv = np.linalg.lstsq(A, -(q**2).sum(axis=1), rcond=None)
    if rank < dim + 1 or sv[-1] / sv[0] < 1e-9:
        raise DegenerateFit(flat)
    c = -0.5 * sol[:dim]
    r2 = c @ c - sol[dim]
    if r2 <= 0:
        raise DegenerateFit(f"algebraic {shape} fit has no real radius")

    def residuals_and_jacobian(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        diff = q - params[:dim]
        dist = np.linalg.norm(diff, axis=1)
        if np.any(dist == 0):
            raise DegenerateFit(f"a point lies at the {shape} centre")
        return dist - params[dim], np.column_stack([-diff / dist[:, None], -np.ones(len(q))])

    params, res, J = _levenberg_marquardt(
        residuals_and_jacobian, np.r_[c, np.sqrt(r2)], max_iter, tol, shape
    )
    # J is dimensionless (unit vectors), so the scaling drops out of (J^T J)^-1.
    cov = _covariance(res * scale, J, short)
    return params[:dim] * scale + mean, float(params[dim] * scale), cov, res * scale


def fit_circle(points: np.ndarray, max_iter: int = 50, tol: float = 1e-12) -> CircleFit:
    """Least-squares circle through points (N, 2): algebraic start, geometric Gauss-Newton.

    Raises DegenerateFit for fewer than 4 points, collinear points or an arc too short to
    fix the radius.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    centre, radius, cov, res = _fit_round(
        p,
        "circle",
        "points are collinear: no circle through them",
        "the arc is too short to determine the circle",
        max_iter,
        tol,
    )
    return CircleFit(centre=centre, radius=radius, covariance=cov, residuals=res)


@dataclass(frozen=True)
class LineFit:
    """A 2-D line through ``point`` (2,) along unit ``direction`` (2,) (total least squares).

    residuals: (N,) signed orthogonal distances; covariance: (2, 2) of (angle rad, offset
    along the normal at the centroid) from the residual scatter.
    """

    point: np.ndarray
    direction: np.ndarray
    covariance: np.ndarray
    residuals: np.ndarray

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))


def fit_line(points: np.ndarray) -> LineFit:
    """Orthogonal-distance line through points (N, 2); DegenerateFit if they coincide."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 3:
        raise DegenerateFit(f"a line fit needs at least 3 points, got {len(p)}")
    c = p.mean(axis=0)
    q = p - c
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    if sv[0] == 0:
        raise DegenerateFit("all points coincide")
    direction, normal = vt[0], vt[1]
    res = q @ normal
    along = q @ direction
    s2 = res @ res / max(len(p) - 2, 1)
    # d(res)/d(angle) = -along, d(res)/d(offset) = -1 (the centroid makes them orthogonal)
    J = np.column_stack([along, np.ones(len(p))])
    cov = s2 * np.linalg.inv(J.T @ J)
    return LineFit(c, direction, cov, res)


@dataclass(frozen=True)
class PlaneFit:
    """Plane n . x + d = 0 with unit normal ``normal`` (3,), through ``centroid`` (3,);
    residuals (N,) signed distances; covariance (3, 3) of (tilt about the plane's first and
    second in-plane axes in rad, offset along the normal), from the residual scatter."""

    normal: np.ndarray
    d: float
    centroid: np.ndarray
    covariance: np.ndarray
    residuals: np.ndarray

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))


def fit_plane(points: np.ndarray) -> PlaneFit:
    """Least-squares plane through points (N, 3); DegenerateFit for collinear points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < 4:
        raise DegenerateFit(f"a plane fit needs at least 4 points, got {len(p)}")
    c = p.mean(axis=0)
    q = p - c
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    if sv[1] < 1e-9 * max(sv[0], 1e-300):
        raise DegenerateFit("points are collinear: no plane through them")
    n = vt[2]
    res = q @ n
    u, v = q @ vt[0], q @ vt[1]
    J = np.column_stack([u, v, np.ones(len(p))])
    cov = (res @ res / max(len(p) - 3, 1)) * np.linalg.inv(J.T @ J)
    return PlaneFit(n, float(-n @ c), c, cov, res)


def fit_plane_ransac(
    points: np.ndarray,
    threshold: float,
    rng: np.random.Generator,
    confidence: float = 0.999,
    max_iter: int = 2000,
) -> tuple[PlaneFit, np.ndarray]:
    """RANSAC plane (adaptive stopping) refined by least squares on its inliers.

    threshold: inlier distance (same unit as the points). Returns the fit and the inlier mask.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < 4:
        raise DegenerateFit(f"a plane fit needs at least 4 points, got {len(p)}")
    best = np.zeros(len(p), dtype=bool)
    needed, it = max_iter, 0
    while it < min(needed, max_iter):
        it += 1
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        inliers = np.abs((p - a) @ n) <= threshold
        if inliers.sum() > best.sum():
            best = inliers
            w = best.mean()
            needed = int(np.ceil(np.log(1 - confidence) / np.log(max(1 - w**3, 1e-12))))
    if best.sum() < 4:
        raise DegenerateFit("no plane supported by at least 4 points within the threshold")
    fit = fit_plane(p[best])
    return fit, np.abs(p @ fit.normal + fit.d) <= threshold


@dataclass(frozen=True)
class SphereFit:
    """centre (3,), radius; covariance (4, 4) of (cx, cy, cz, r); residuals (N,) radial."""

    centre: np.ndarray
    radius: float
    covariance: np.ndarray
    residuals: np.ndarray

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))


def fit_sphere(points: np.ndarray, max_iter: int = 50, tol: float = 1e-12) -> SphereFit:
    """Sphere through points (N, 3): linear start, geometric Gauss-Newton refinement."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    centre, radius, cov, res = _fit_round(
        p,
        "sphere",
        "points are coplanar: no sphere through them",
        "the points cover too little of the sphere",
        max_iter,
        tol,
    )
    return SphereFit(centre, radius, cov, res)
