"""The ring as two concentric circles in space, fitted jointly to both views' edge points.

Parameters: the centre (3, mm, rig frame), the normal (2: a tangent step from the start's),
the inner and outer radius (mm). Each edge point's residual is its Sampson distance, in
ideal (undistorted) pixels, from the image of its circle (the conic H^-T diag(1, 1, -r^2)
H^-1 of the plane-to-image homography H), over its contour's scatter sigma. The centre is
thus the circle's centre, not the centroid of an ellipse (which perspective moves off it).

Start: each view's conic gives the circle's normal two ways (the cone's circular sections)
and its centre up to scale; the pair of normals the two views agree on is kept, the centre
triangulated from the two views' centre directions, the radii scaled to it.

Uncertainty: the fit's covariance from the points' scatter, times the correlation of
neighbouring residuals and the Birge ratio where the residuals' chi-square rejects the
scatter (measurement.consistency: the views do not quite agree on one circle), plus the
calibration's: the parameters' response to the cameras' parameters and the pose (implicit
differentiation of the fit's normal equations, the residuals' derivatives by central
differences), through the calibration's covariance.
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from measurement.camera import CameraIntrinsics, undistort_points
from measurement.consistency import Consistency
from measurement.errors import MeasurementError
from measurement.fitting import EllipseFit, fit_ellipse_direct
from measurement.flange.edges import ContourEdge
from measurement.flange.segment import Ellipse
from measurement.geometry import PosedCamera
from measurement.rig_sensitivity import calibration_jacobian

CALIBRATION_STRIDE = 8


@dataclass(frozen=True, eq=False)
class RingView:
    """One camera's view of the ring: the camera, its pose, the inner and outer contours."""

    camera: PosedCamera
    inner: ContourEdge
    outer: ContourEdge


@dataclass(frozen=True, eq=False)
class Ring3D:
    """The fitted ring: centre (3,) mm and unit normal (3,) (facing the rig) in the rig frame,
    radii (inner, outer) mm; covariance (7, 7) of (centre, normal tangent step along
    ``tangent`` (2, 3), radii): the fit's plus the calibration's (``calibration_covariance``,
    None where the calibration states none); rms_ratio: the joint fit's residual RMS over
    the free ellipses' (1: the views agree on one circle), per view; check: the residuals'
    chi-square against the points' scatter (its factor inflates the fit's share of u)."""

    centre: np.ndarray
    normal: np.ndarray
    radii: np.ndarray
    tangent: np.ndarray
    covariance: np.ndarray
    calibration_covariance: np.ndarray | None
    rms_ratio: tuple[float, ...]
    check: Consistency


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """(2, 3) an orthonormal basis of the plane square to n."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    return np.vstack([e1, np.cross(n, e1)])


def _unpack(
    x: np.ndarray, n0: np.ndarray, tangent: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = n0 + x[3:5] @ tangent
    return x[:3], n / np.linalg.norm(n), x[5:7]


def ideal_pixels(points_px: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Frame pixels (N, 2) -> homogeneous ideal pixels (N, 3): undistorted, the camera's K."""
    xy = undistort_points(points_px, camera)
    return np.column_stack([xy, np.ones(len(xy))]) @ camera.camera_matrix.T


def image_conic(
    K_inv: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    centre: np.ndarray,
    normal: np.ndarray,
    r: float,
) -> np.ndarray:
    """(3, 3) the conic of the circle (centre, normal, radius r; rig frame) in the ideal
    pixels of a camera (K_inv: its inverse camera matrix; x^T C x = 0). The ray through x
    meets the plane at P = (N.C / N.x) x (C, N: the centre and normal in the camera), and
    |P - C| = r: |M x|^2 = r^2 (N.x)^2 with M = (N.C) I - C N^T."""
    C, N = R @ centre + t, R @ normal
    M = (N @ C) * np.eye(3) - np.outer(C, N)
    return K_inv.T @ (M.T @ M - r * r * np.outer(N, N)) @ K_inv


def sampson(C: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Sampson distances (N,) of homogeneous points x (N, 3) (last coordinate 1) from the
    conic C: its value over its gradient's length, the orthogonal distance to first order."""
    Cx = x @ C
    return np.einsum("ij,ij->i", Cx, x) / (2 * np.hypot(Cx[:, 0], Cx[:, 1]))


def _view_ellipse_conic(fit: EllipseFit, camera: CameraIntrinsics) -> np.ndarray:
    """(3, 3) the ellipse ``fit`` (frame pixels) as a conic in the camera's normalised
    coordinates, through 64 of its points undistorted."""
    pts, _ = Ellipse.of_fit(fit).points(np.linspace(0, 2 * np.pi, 64, endpoint=False))
    conic = fit_ellipse_direct(undistort_points(pts, camera))
    A, B, Cc, D, E, F = conic.coefficients
    Q = np.array([[A, B / 2, D / 2], [B / 2, Cc, E / 2], [D / 2, E / 2, F]])
    # back from the fit's centred, scaled coordinates q = (p - origin) / scale
    T = np.array([[1 / conic.scale, 0, -conic.origin[0] / conic.scale],
                  [0, 1 / conic.scale, -conic.origin[1] / conic.scale],
                  [0, 0, 1]])  # fmt: skip
    return T.T @ Q @ T


def circle_poses(Q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The two circles (centre (3,), unit normal facing the camera, radius) a camera's cone
    x^T Q x = 0 (normalised coordinates) cuts, at the scale where the plane is at unit
    distance along its section direction: scale both to the real radius.

    In the cone's eigenframe (l1 >= l2 > 0 > l3), l2 |P|^2 = (sqrt(l2 - l3) z - sqrt(l1 - l2)
    x) (sqrt(l2 - l3) z + sqrt(l1 - l2) x): a plane setting either factor to 1 cuts the cone
    where the other is a sphere through the apex, so in a circle."""
    w, V = np.linalg.eigh(Q)
    if (w > 0).sum() == 1:  # two negative: flip the cone's sign
        w, V = -w[::-1], V[:, ::-1]
    order = np.argsort(-w)
    l1, l2, l3 = w[order]
    V = V[:, order]
    if not (l2 > 0 > l3):
        raise MeasurementError("the ring's image is no ellipse in front of the camera")
    a, b = np.sqrt(max(l1 - l2, 0.0)), np.sqrt(l2 - l3)
    out = []
    for sign in (1.0, -1.0):
        plane = np.array([-sign * a, 0.0, b])  # plane . P = 1
        sphere = np.array([sign * a, 0.0, b]) / l2  # |P - s|^2 = |s|^2, s = sphere / 2
        s = sphere / 2
        n2 = plane @ plane
        centre = s + (1 - plane @ s) / n2 * plane
        radius = np.sqrt(max(s @ s - (1 - plane @ s) ** 2 / n2, 0.0))
        centre, normal = V @ centre, V @ (plane / np.sqrt(n2))
        if centre[2] < 0:  # the other nappe: the same circle mirrored through the apex
            centre = -centre
        if normal @ centre > 0:
            normal = -normal
        out.append((centre, normal, float(radius)))
    return out


def _start(views: Sequence[RingView]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, normal, radii) from the views' conics, the normals the views agree on."""
    options = []
    for view in views:
        cam, R, t = view.camera
        per_contour = [
            circle_poses(_view_ellipse_conic(c.ellipse, cam)) for c in (view.inner, view.outer)
        ]
        options.append((R, t, per_contour))
    (R1, t1, c1), (R2, t2, c2) = options[:2]
    best = None
    for i in range(2):
        for j in range(2):
            n1, n2 = R1.T @ c1[1][i][1], R2.T @ c2[1][j][1]
            angle = np.arccos(np.clip(n1 @ n2, -1, 1))
            if best is None or angle < best[0]:
                best = (angle, i, j)
    assert best is not None
    _, i, j = best
    # centre: the two views' centre directions, triangulated (midpoint of closest approach)
    o1, o2 = -R1.T @ t1, -R2.T @ t2
    d1 = R1.T @ c1[1][i][0]
    d2 = R2.T @ c2[1][j][0]
    d1, d2 = d1 / np.linalg.norm(d1), d2 / np.linalg.norm(d2)
    A = np.column_stack([d1, -d2])
    s1, s2 = np.linalg.lstsq(A, o2 - o1, rcond=None)[0]
    centre = 0.5 * (o1 + s1 * d1 + o2 + s2 * d2)
    normal = R1.T @ c1[1][i][1] + R2.T @ c2[1][j][1]
    normal /= np.linalg.norm(normal)
    radii = []
    for poses in c1:  # inner, outer: the view-scale radius times the distance ratio
        c_l, _, r_l = max(poses, key=lambda pose: float(R1.T @ pose[1] @ normal))
        radii.append(r_l * np.linalg.norm(R1 @ centre + t1) / np.linalg.norm(c_l))
    return centre, normal, np.array(radii)


@dataclass(frozen=True, eq=False)
class _Problem:
    """The fit's residuals as a function of the parameters and the cameras."""

    views: Sequence[RingView]
    normal0: np.ndarray
    tangent: np.ndarray

    def points(self, cameras: Sequence[PosedCamera]) -> list[tuple[np.ndarray, np.ndarray]]:
        return [
            (ideal_pixels(v.inner.points, cam[0]), ideal_pixels(v.outer.points, cam[0]))
            for v, cam in zip(self.views, cameras, strict=True)
        ]

    def residuals(
        self,
        x: np.ndarray,
        cameras: Sequence[PosedCamera],
        points: list[tuple[np.ndarray, np.ndarray]],
    ) -> np.ndarray:
        centre, normal, radii = _unpack(x, self.normal0, self.tangent)
        out = []
        for v, (cam, R, t), pts in zip(self.views, cameras, points, strict=True):
            K_inv = np.linalg.inv(cam.camera_matrix)
            for contour, r, p in zip((v.inner, v.outer), radii, pts, strict=True):
                C = image_conic(K_inv, R, t, centre, normal, r)
                out.append(sampson(C, p) / contour.sigma_px)
        return np.concatenate(out)

    def thinned(self, stride: int) -> tuple["_Problem", np.ndarray]:
        """The problem on every stride-th edge point, and those points' rows (indices into
        the full problem's residuals)."""
        views, rows, start = [], [], 0
        for v in self.views:
            for contour in (v.inner, v.outer):
                rows.append(start + np.arange(0, len(contour.points), stride))
                start += len(contour.points)
            views.append(
                replace(
                    v,
                    inner=replace(v.inner, points=v.inner.points[::stride]),
                    outer=replace(v.outer, points=v.outer.points[::stride]),
                )
            )
        return _Problem(views, self.normal0, self.tangent), np.concatenate(rows)


def fit_ring(views: Sequence[RingView], calibration_covariance: np.ndarray | None) -> Ring3D:
    """The ring fitted to two views (the rig's reference camera first); the calibration's
    covariance (6 + p1 + p2: the second camera's pose, then both cameras' covariance_params,
    as CameraPose.covariance) adds its share of the uncertainty."""
    if len(views) != 2:
        raise MeasurementError(f"a flange is measured from 2 views, got {len(views)}")
    centre, normal, radii = _start(views)
    cameras = [v.camera for v in views]
    # twice: the second fit, from the first's solution, states the covariance in a tangent
    # basis at its own normal
    for _ in range(2):
        problem = _Problem(views, normal, tangent_basis(normal))
        points = problem.points(cameras)
        fit = least_squares(
            problem.residuals,
            np.r_[centre, 0.0, 0.0, radii],
            args=(cameras, points),
            method="lm",
            x_scale="jac",
        )
        if not fit.success:
            raise MeasurementError(f"the ring's 3D circle did not converge: {fit.message}")
        centre, normal, radii = _unpack(fit.x, problem.normal0, problem.tangent)
    J = fit.jac
    n, p = J.shape
    dof = n - p
    check = Consistency("the edges' residuals about the 3D circle", float(fit.fun @ fit.fun), dof)
    try:
        JtJ_inv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError as exc:
        raise MeasurementError("the ring's 3D circle is not determined by its edges") from exc
    correlation = max(
        max(v.inner.correlation, v.outer.correlation) for v in views
    )  # the worst contour's: one factor for the whole fit
    cov = JtJ_inv * check.factor**2 * correlation
    cal_cov = None
    if calibration_covariance is not None:
        # on every 8th point: the calibration moves the whole edge smoothly, and its
        # derivatives cost two fits' residuals per calibration parameter
        few, rows = problem.thinned(CALIBRATION_STRIDE)
        D = calibration_jacobian(
            lambda moved: few.residuals(fit.x, moved, few.points(moved)),
            (cameras[0], cameras[1]),
            calibration_covariance,
        )
        Js = J[rows]
        G = -np.linalg.solve(Js.T @ Js, Js.T @ D)
        cal_cov = G @ calibration_covariance @ G.T
        cov = cov + cal_cov
    sizes = [len(v.inner.points) + len(v.outer.points) for v in views]
    split = np.split(fit.fun, np.cumsum(sizes)[:-1])
    ratios = tuple(float(np.sqrt(np.mean(r**2))) for r in split)
    return Ring3D(centre, normal, radii, problem.tangent, cov, cal_cov, ratios, check)
