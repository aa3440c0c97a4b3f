"""Geometric fits that return parameters, residual RMS and parameter covariance."""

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


def fit_circle(points: np.ndarray, max_iter: int = 50, tol: float = 1e-12) -> CircleFit:
    """Least-squares circle through points (N, 2): algebraic start, geometric Gauss-Newton.

    Data are centred and scaled before the algebraic solve; the refinement minimises the sum
    of squared orthogonal distances. Raises DegenerateFit for fewer than 4 points, collinear
    points or an arc too short to fix the radius.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 4:
        raise DegenerateFit(f"a circle fit needs at least 4 points, got {len(p)}")
    mean = p.mean(axis=0)
    scale = np.sqrt(((p - mean) ** 2).sum(axis=1).mean())
    if scale == 0:
        raise DegenerateFit("all points coincide")
    q = (p - mean) / scale
    # Kasa: x^2 + y^2 + D x + E y + F = 0
    A = np.column_stack([q, np.ones(len(q))])
    rhs = -(q**2).sum(axis=1)
    sol, _, rank, sv = np.linalg.lstsq(A, rhs, rcond=None)
    if rank < 3 or sv[-1] / sv[0] < 1e-9:
        raise DegenerateFit("points are collinear: no circle through them")
    c = -0.5 * sol[:2]
    r2 = c @ c - sol[2]
    if r2 <= 0:
        raise DegenerateFit("algebraic circle fit has no real radius")
    params = np.array([c[0], c[1], np.sqrt(r2)])
    for _ in range(max_iter):
        diff = q - params[:2]
        dist = np.hypot(diff[:, 0], diff[:, 1])
        if np.any(dist == 0):
            raise DegenerateFit("a point lies at the circle centre")
        res = dist - params[2]
        J = np.column_stack([-diff / dist[:, None], -np.ones(len(q))])
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        params += step
        if np.abs(step).max() < tol:
            break
    else:
        raise NotConverged("geometric circle fit did not converge")
    diff = q - params[:2]
    dist = np.hypot(diff[:, 0], diff[:, 1])
    res = (dist - params[2]) * scale
    J = np.column_stack([-diff / dist[:, None], -np.ones(len(q))])
    JTJ = J.T @ J
    if np.linalg.cond(JTJ) > 1e12:
        raise DegenerateFit("the arc is too short to determine the circle")
    dof = max(len(p) - 3, 1)
    # J is dimensionless (unit vectors), so the scaling drops out of (J^T J)^-1.
    cov = (res @ res / dof) * np.linalg.inv(JTJ)
    return CircleFit(
        centre=params[:2] * scale + mean,
        radius=float(params[2] * scale),
        covariance=cov,
        residuals=res,
    )
