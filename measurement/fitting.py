"""Geometric fits that return parameters, residual RMS and parameter covariance."""

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from measurement.errors import DegenerateFit, NotConverged


@dataclass(frozen=True, eq=False)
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


Model = TypeVar("Model")


def fit_rejecting_outliers(
    points: np.ndarray,
    fit: Callable[[np.ndarray], Model],
    distances: Callable[[Model, np.ndarray], np.ndarray],
    sigmas: float = 4.0,
    rounds: int = 5,
) -> tuple[Model, np.ndarray]:
    """fit(points (N, D)) again and again, keeping the points whose signed distance from the
    last fit lies within ``sigmas`` robust standard deviations (1.4826 MAD) of the inliers'
    median. Every round judges all points, so good points dropped by an early,
    outlier-pulled fit come back. Returns the model and the inlier mask (N,)."""
    keep = np.ones(len(points), dtype=bool)
    model = fit(points)
    for _ in range(rounds):
        res = distances(model, points)
        centre = np.median(res[keep])
        spread = 1.4826 * np.median(np.abs(res[keep] - centre))
        inliers = np.abs(res - centre) <= sigmas * max(spread, 1e-12)
        if np.array_equal(inliers, keep):
            break
        keep = inliers
        model = fit(points[keep])
    return model, keep


ResidualsAndJacobian = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray] | None]


def _levenberg_marquardt(
    fun: ResidualsAndJacobian, params: np.ndarray, max_iter: int, tol: float, shape: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimise |res(params)|^2 from params (P,); fun returns (res (N,), J (N, P)), or None
    where the parameters leave the model's domain (the step is then refused).

    Returns the parameters, residuals and Jacobian at the minimum. Marquardt's scaled
    damping with Nielsen's update (from the ratio of actual to predicted decrease), so long
    curved valleys (short arcs) are followed without oscillating. Stops when a step's largest
    component is below tol; NotConverged after max_iter trial steps.
    """
    start = fun(params)
    if start is None:
        raise DegenerateFit(f"the algebraic {shape} start lies outside the model")
    res, J = start
    lam, grow = 1e-3, 2.0
    for _ in range(max_iter):
        damping = np.sqrt(lam * np.diag(J.T @ J))
        step, *_ = np.linalg.lstsq(
            np.vstack([J, np.diag(damping)]), np.r_[-res, np.zeros(len(params))], rcond=None
        )
        if np.abs(step).max() < tol:
            return params, res, J
        trial = fun(params + step)
        predicted = res @ res - np.sum((res + J @ step) ** 2)
        if trial is not None and trial[0] @ trial[0] <= res @ res:
            gain = (res @ res - trial[0] @ trial[0]) / max(predicted, np.finfo(float).tiny)
            params, (res, J) = params + step, trial
            lam *= max(1 / 3, 1 - (2 * min(gain, 1.0) - 1) ** 3)
            grow = 2.0
        else:
            lam *= grow
            grow *= 2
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


@dataclass(frozen=True, eq=False)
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


def _orthogonal_fit(
    points: np.ndarray, dim: int, what: str, degenerate: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Total least squares of a hyperplane (a line in 2-D, a plane in 3-D) through points
    (N, dim): centroid, in-plane axes (dim - 1, dim), unit normal, signed residuals (N,), and
    the covariance (dim, dim) of (tilts about the in-plane axes in rad, offset along the
    normal) from the residual scatter. DegenerateFit(degenerate) where the points span fewer
    than dim - 1 directions."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, dim)
    if len(p) < dim + 1:
        raise DegenerateFit(f"{what} fit needs at least {dim + 1} points, got {len(p)}")
    c = p.mean(axis=0)
    q = p - c
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    if sv[dim - 2] <= 1e-9 * max(sv[0], 1e-300):
        raise DegenerateFit(degenerate)
    normal = vt[dim - 1]
    res = q @ normal
    # d(res)/d(tilt about axis k) = -(q . axis_k), d(res)/d(offset) = -1 (the centroid makes
    # them orthogonal)
    J = np.column_stack([q @ vt[k] for k in range(dim - 1)] + [np.ones(len(p))])
    cov = (res @ res / max(len(p) - dim, 1)) * np.linalg.inv(J.T @ J)
    return c, vt[: dim - 1], normal, res, cov


def fit_line(points: np.ndarray) -> LineFit:
    """Orthogonal-distance line through points (N, 2); DegenerateFit if they coincide."""
    c, axes, _, res, cov = _orthogonal_fit(points, 2, "a line", "all points coincide")
    return LineFit(c, axes[0], cov, res)


@dataclass(frozen=True, eq=False)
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
    c, _, n, res, cov = _orthogonal_fit(
        points, 3, "a plane", "points are collinear: no plane through them"
    )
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


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class EllipseFit:
    """An ellipse fitted to N points, in the points' own units and frame.

    centre: (2,); a >= b: semi-major and semi-minor axes; angle: direction of the major axis
    in rad from +x towards +y, in (-pi/2, pi/2]; covariance: (5, 5) of (cx, cy, a, b, angle)
    from the residual scatter; residuals: (N,) signed orthogonal distances (outside positive).
    """

    centre: np.ndarray
    a: float
    b: float
    angle: float
    covariance: np.ndarray
    residuals: np.ndarray

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Signed orthogonal distances (N,) of points (N, 2) from the ellipse, outside positive."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        u = (np.asarray(points, dtype=np.float64) - self.centre) @ np.array([[c, -s], [s, c]])
        foot = _ellipse_foot_points(u, self.a, self.b)
        inside = (u[:, 0] / self.a) ** 2 + (u[:, 1] / self.b) ** 2 < 1
        return np.where(inside, -1.0, 1.0) * np.linalg.norm(u - foot, axis=1)


def _direct_ellipse_conic(q: np.ndarray) -> np.ndarray:
    """Halir-Flusser direct least-squares ellipse through centred, scaled points q (N, 2).

    Returns the conic (6,) (A, B, C, D, E, F) of A x^2 + B xy + C y^2 + D x + E y + F = 0
    with 4 A C - B^2 > 0. Raises DegenerateFit where no ellipse-constrained solution exists.
    """
    x, y = q.T
    D1 = np.column_stack([x * x, x * y, y * y])  # (N, 3) quadratic part
    D2 = np.column_stack([x, y, np.ones(len(q))])  # (N, 3) linear part
    S1, S2, S3 = D1.T @ D1, D1.T @ D2, D2.T @ D2
    T = -np.linalg.solve(S3, S2.T)  # linear part as a function of the quadratic part
    M = S1 + S2 @ T
    M = np.vstack([M[2] / 2, -M[1], M[0] / 2])  # C1^-1 M for the constraint 4AC - B^2 = 1
    _, vecs = np.linalg.eig(M)
    vecs = np.real(vecs)
    constraint = 4 * vecs[0] * vecs[2] - vecs[1] ** 2
    if not np.any(constraint > 0):
        raise DegenerateFit("no ellipse fits the points (the direct fit found no ellipse)")
    quad = vecs[:, np.argmax(constraint)]
    return np.r_[quad, T @ quad]


@dataclass(frozen=True, eq=False)
class Conic:
    """The conic A x^2 + B x y + C y^2 + D x + E y + F = 0, coefficients (6,), in the
    centred, scaled coordinates (p - origin) / scale of points p (N, 2)."""

    coefficients: np.ndarray
    origin: np.ndarray
    scale: float

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Sampson distances (N,) of points (N, 2), in their units: the conic's value over
        its gradient's length, the orthogonal distance to first order (sign: the conic's)."""
        x, y = ((np.asarray(points, dtype=np.float64) - self.origin) / self.scale).T
        A, B, C, D, E, F = self.coefficients
        value = A * x * x + B * x * y + C * y * y + D * x + E * y + F
        gradient = np.hypot(2 * A * x + B * y + D, B * x + 2 * C * y + E)
        return value / gradient * self.scale


def fit_ellipse_direct(points: np.ndarray) -> Conic:
    """Halir-Flusser direct least-squares ellipse through points (N, 2), centred and scaled:
    no iterations, so a cheap start or a robust pre-fit; biased on short arcs (use
    fit_ellipse for the final geometry). DegenerateFit as fit_ellipse."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 5:
        raise DegenerateFit(f"an ellipse fit needs at least 5 points, got {len(p)}")
    q, mean, scale = _centred_scaled(p)
    conic = _direct_ellipse_conic(q)
    # sign: negative inside, as the orthogonal distances of EllipseFit
    return Conic(conic * np.sign(conic[0] + conic[2]), mean, scale)


def ellipse_from_conic(conic: np.ndarray) -> np.ndarray:
    """Conic (6,) with 4AC - B^2 > 0 -> (cx, cy, a, b, angle) with a >= b; DegenerateFit for an
    imaginary or point ellipse."""
    A, B, C, D, E, F = conic * np.sign(conic[0] + conic[2])  # positive definite Q
    Q = np.array([[A, B / 2], [B / 2, C]])
    centre = np.linalg.solve(2 * Q, -np.array([D, E]))
    f_centre = F + (D * centre[0] + E * centre[1]) / 2  # conic value at the centre
    lam, vec = np.linalg.eigh(Q)  # ascending: the smaller eigenvalue goes with the major axis
    axes2 = -f_centre / lam
    if np.any(axes2 <= 0):
        raise DegenerateFit("the fitted conic is an imaginary or point ellipse")
    return np.r_[centre, np.sqrt(axes2), np.arctan2(vec[1, 0], vec[0, 0])]


def _ellipse_foot_points(u: np.ndarray, a: float, b: float, max_iter: int = 100) -> np.ndarray:
    """Nearest points (N, 2) on the axis-aligned ellipse (x/a)^2 + (y/b)^2 = 1 to u (N, 2).

    Eberly's formulation for a >= b in the first quadrant (signs restored after): the foot of
    (y0, y1) is (r0 y0 / (s + r0), y1 / (s + 1)), r0 = (a/b)^2, at the root s > -1 of the
    convex, decreasing g(s) = (r0 z0 / (s + r0))^2 + (z1 / (s + 1))^2 - 1, z = (y0/a, y1/b),
    found by Newton steps kept inside a shrinking bracket. Any a, b > 0.
    """
    if a < b:
        return _ellipse_foot_points(u[:, ::-1], b, a, max_iter)[:, ::-1]
    y0, y1 = np.abs(u).T
    on_axis = y1 == 0  # the root sits on the pole s = -1: solved in closed form below
    z0, z1 = y0 / a, np.where(on_axis, 1.0, y1 / b)
    r0 = (a / b) ** 2
    n0 = r0 * z0
    lo = z1 - 1  # g(lo) >= 0 >= g(hi)
    hi = np.maximum(np.hypot(n0, z1) - 1, 0.0)
    s = np.clip(0.0, lo, hi)  # points near the ellipse have their root near 0
    for _ in range(max_iter):
        t0, t1 = n0 / (s + r0), z1 / (s + 1)
        g = t0**2 + t1**2 - 1
        lo, hi = np.where(g > 0, s, lo), np.where(g < 0, s, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = s + g / (2 * (t0**2 / (s + r0) + t1**2 / (s + 1)))
        new = np.where((newton > lo) & (newton < hi), newton, (lo + hi) / 2)
        done = (g == 0) | (np.abs(new - s) <= 4 * np.finfo(float).eps * (1 + np.abs(s)))
        s = np.where(g == 0, s, new)
        if done.all():
            break
    foot = np.column_stack([r0 * y0 / (s + r0), y1 / (s + 1)])
    # on the major axis the foot leaves the axis for points inside the evolute's cusp
    inside = on_axis & (a * y0 < a * a - b * b)
    x0 = np.divide(a * a * y0, a * a - b * b, out=np.minimum(y0, a), where=inside)
    axis_foot = np.column_stack([x0, b * np.sqrt(np.clip(1 - (x0 / a) ** 2, 0, 1))])
    foot[on_axis] = axis_foot[on_axis]
    return foot * np.where(u < 0, -1.0, 1.0)


def _ellipse_residuals_and_jacobian(
    q: np.ndarray, params: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Signed orthogonal distances (N,) of centred, scaled points q (N, 2) from the ellipse
    params (cx, cy, a, b, angle) and their Jacobian (N, 5); None for a non-positive semi-axis.

    At the foot point the distance is stationary in the ellipse parameter, so its gradient is
    minus the outward normal dotted with the foot point's derivative (envelope theorem).
    Raises DegenerateFit for a semi-axis past 100 (the points have unit RMS radius): the fit is
    running off towards a parabola, hyperbola or line pair.
    """
    cx, cy, a, b, angle = params
    if max(a, b) > 100:
        raise DegenerateFit(
            "no ellipse fits the points: the fit runs off towards a parabola, hyperbola or "
            "line pair"
        )
    if a <= 0 or b <= 0:
        return None
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])  # ellipse frame -> points' frame
    u = (q - [cx, cy]) @ R  # (N, 2) in the ellipse frame
    foot = _ellipse_foot_points(u, a, b)
    normal = foot / [a * a, b * b]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    res = np.einsum("ij,ij->i", u - foot, normal)
    cos_t, sin_t = foot[:, 0] / a, foot[:, 1] / b
    n_pts = normal @ R.T  # (N, 2) normals in the points' frame
    J = -np.column_stack(
        [
            n_pts,
            normal[:, 0] * cos_t,
            normal[:, 1] * sin_t,
            -normal[:, 0] * b * sin_t + normal[:, 1] * a * cos_t,
        ]
    )
    return res, J


def fit_ellipse(points: np.ndarray, max_iter: int = 100, tol: float = 1e-10) -> EllipseFit:
    """Least-squares ellipse through points (N, 2): a direct (Halir-Flusser) algebraic start
    on centred, scaled points, then Levenberg-Marquardt on the orthogonal distances.

    The covariance is the linearised one: it matches the scatter on full ellipses and on
    arcs down to 90 degrees at noise of 0.2 % of the semi-minor axis, but is optimistic
    (about 2x in standard deviation) on a 90-degree arc at 0.8 %.

    Raises DegenerateFit for fewer than 5 points, collinear points, points that no ellipse
    fits (on a hyperbola, parabola or line pair), an arc too short to fix the ellipse, or
    points on a circle (its angle is undefined: use fit_circle).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 5:
        raise DegenerateFit(f"an ellipse fit needs at least 5 points, got {len(p)}")
    q, mean, scale = _centred_scaled(p)
    sv = np.linalg.svd(q, compute_uv=False)
    if sv[1] < 1e-9 * sv[0]:
        raise DegenerateFit("points are collinear: no ellipse through them")
    start = ellipse_from_conic(_direct_ellipse_conic(q))
    params, res, J = _levenberg_marquardt(
        lambda x: _ellipse_residuals_and_jacobian(q, x), start, max_iter, tol, "ellipse"
    )
    cx, cy, a, b, angle = params
    if a < b:
        a, b, angle = b, a, angle + np.pi / 2
        J = J[:, [0, 1, 3, 2, 4]]
    angle = float(np.pi / 2 - (np.pi / 2 - angle) % np.pi)
    cov = _covariance(
        res, J, "the arc is too short to determine the ellipse, or a circle leaves its angle free"
    )
    units = np.array([scale, scale, scale, scale, 1.0])  # angle is scale-free
    return EllipseFit(
        centre=np.array([cx, cy]) * scale + mean,
        a=float(a * scale),
        b=float(b * scale),
        angle=angle,
        covariance=cov * np.outer(units, units),
        residuals=res * scale,
    )
