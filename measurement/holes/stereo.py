"""Hole centres in 3-D from a calibrated stereo pair: epipolar matching, perspective-correct
triangulation with covariance, and the diameter of each hole on its plane.

Frames: every 3-D result is in the rig's reference frame (the reference camera's, "ref"),
mm. Image quantities are in ideal pixels: undistorted and mapped through the camera's own
matrix, where the image of a circle is exactly an ellipse (see measurement.holes.extract).

The image of a circle's centre is not the centre of the circle's image (an ellipse) unless
the circle faces the camera: at paper 000's 10 degrees of convergence and 75 px radius the two
differ by about 0.3 px, in opposite directions in the two views, which is 0.09 mm of depth.
Each ellipse centre is corrected by that offset, computed from the circle in 3-D (centre,
plane normal and radius from the previous round), and triangulated again.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.optimize import linear_sum_assignment

from measurement.camera import CameraIntrinsics
from measurement.consistency import correlation_factor
from measurement.errors import DegenerateFit, InvalidInput
from measurement.fitting import EllipseFit, fit_circle, fit_plane, fit_plane_ransac
from measurement.geometry import PosedCamera, triangulate
from measurement.pose import Pose, camera_centre

CORRECTION_ROUNDS = 2
PLANE_TOLERANCE_MM = 1.0
MIN_DIAMETER_POINTS = 12


class HoleView(Protocol):
    """A hole's image in one camera: its ellipse and the rim points it was fitted to
    (ideal pixels; (0, 2) where a detector gives none)."""

    @property
    def ellipse(self) -> EllipseFit: ...

    @property
    def rim_ideal(self) -> np.ndarray: ...


@dataclass(frozen=True)
class StereoPair:
    """Two cameras of a calibrated rig with ideal (distortion-free) intrinsics, each posed
    in the reference frame: (intrinsics, R_cam_ref, t_cam_ref)."""

    first: PosedCamera
    second: PosedCamera

    @classmethod
    def of(
        cls,
        first: tuple[CameraIntrinsics, np.ndarray, np.ndarray],
        second: tuple[CameraIntrinsics, np.ndarray, np.ndarray],
    ) -> "StereoPair":
        """From the calibrated cameras and poses; their distortion is dropped, since hole
        observations are in ideal pixels."""
        return cls(*((ideal_camera(c), R, t) for c, R, t in (first, second)))

    @property
    def cameras(self) -> tuple[PosedCamera, PosedCamera]:
        return self.first, self.second

    def fundamental(self) -> np.ndarray:
        """F (3, 3) with x2^T F x1 = 0 for ideal pixels x1 of the first camera, x2 of the
        second."""
        (c1, R1, t1), (c2, R2, t2) = self.cameras
        E = Pose(R2, t2).compose(Pose(R1, t1).inverse()).essential()  # camera 1 in camera 2
        return np.linalg.inv(c2.camera_matrix).T @ E @ np.linalg.inv(c1.camera_matrix)


def ideal_camera(camera: CameraIntrinsics) -> CameraIntrinsics:
    """The same camera matrix without lens distortion."""
    return CameraIntrinsics(camera.camera_matrix, np.zeros(5), camera.width, camera.height)


def epipolar_distances(pair: StereoPair, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """(N, M) distance, second camera's px, of each point x2 (M, 2) from the epipolar line of
    each x1 (N, 2)."""
    h1 = np.column_stack([x1, np.ones(len(x1))])
    h2 = np.column_stack([x2, np.ones(len(x2))])
    lines = h1 @ pair.fundamental().T  # (N, 3) lines in the second image
    return np.abs(lines @ h2.T) / np.hypot(lines[:, :1], lines[:, 1:2])


def midpoints(pair: StereoPair, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Midpoints (N, 3) ref of the closest approach of the rays through x1[n], x2[n] (N, 2)."""
    origins, dirs = [], []
    for (cam, R, t), x in zip(pair.cameras, (x1, x2), strict=True):
        ray = np.column_stack([x, np.ones(len(x))]) @ np.linalg.inv(cam.camera_matrix).T
        dirs.append(ray @ R)  # camera -> ref
        origins.append(camera_centre(R, t))
    d1, d2 = dirs
    w = origins[0] - origins[1]
    a, b, c = (d1 * d1).sum(1), (d1 * d2).sum(1), (d2 * d2).sum(1)
    d, e = (d1 * w).sum(1), (d2 * w).sum(1)
    den = a * c - b * b
    s = (b * e - c * d) / den
    u = (a * e - b * d) / den
    return 0.5 * (origins[0] + s[:, None] * d1 + origins[1] + u[:, None] * d2)


@dataclass(frozen=True, eq=False)
class Matches:
    """pairs: (P, 2) indices (first view, second view) of matched holes; epipolar_px: (P,)
    their epipolar distances; unmatched: per view, the indices left over."""

    pairs: np.ndarray
    epipolar_px: np.ndarray
    unmatched: tuple[np.ndarray, np.ndarray]


def match_holes(
    pair: StereoPair,
    first: Sequence[HoleView],
    second: Sequence[HoleView],
    diameters_mm: np.ndarray,
    distance_mm: tuple[float, float],
    max_epipolar_px: float,
    diameter_tolerance: float = 0.25,
) -> Matches:
    """One-to-one matches of holes between the two views.

    Holes in a row along the baseline share an epipolar line, so the line alone (or the
    left-to-right order) cannot pair them: a candidate pair must also triangulate to a
    distance from the reference camera within ``distance_mm``, and to a diameter (its
    ellipses' size at that depth) within ``diameter_tolerance`` of one of ``diameters_mm``.
    Among the candidates the assignment of least total cost wins: the epipolar distance plus
    max_epipolar_px per PLANE_TOLERANCE_MM off the plane most candidates lie on (RANSAC), so
    that of two holes on one epipolar line the one on the part's surface is taken.
    """
    if not first or not second:
        return Matches(
            np.zeros((0, 2), np.intp),
            np.zeros(0),
            (np.arange(len(first)), np.arange(len(second))),
        )
    x1 = np.array([h.ellipse.centre for h in first])
    x2 = np.array([h.ellipse.centre for h in second])
    dist = epipolar_distances(pair, x1, x2)
    i, j = np.nonzero(dist <= max_epipolar_px)
    cost = np.full(dist.shape, np.inf)
    if i.size:
        points = midpoints(pair, x1[i], x2[j])
        depth = np.linalg.norm(points, axis=1)
        size = np.zeros(i.size)
        for (cam, R, t), views, k in zip(pair.cameras, (first, second), (i, j), strict=True):
            z = points @ R[2] + t[2]
            axes = np.array([np.sqrt(views[int(n)].ellipse.a * views[int(n)].ellipse.b) for n in k])
            size += axes * z / cam.camera_matrix[0, 0]  # radius mm
        ratio = size[:, None] / (np.asarray(diameters_mm)[None, :] / 2)  # two views: 2 r each
        fits = np.abs(ratio / 2 - 1).min(axis=1) <= diameter_tolerance
        ok = (depth >= distance_mm[0]) & (depth <= distance_mm[1]) & fits
        # holes a pitch apart along an epipolar line tie on it; what breaks the tie is that
        # the right pairs lie on one surface: the plane most candidates agree on
        off_plane = np.zeros(i.size)
        try:
            plane, _ = fit_plane_ransac(points[ok], PLANE_TOLERANCE_MM, np.random.default_rng(0))
            off_plane = np.abs(points @ plane.normal + plane.d)
        except DegenerateFit:
            pass  # fewer than 4 candidates agree on a plane: the epipolar distance decides
        cost[i[ok], j[ok]] = (
            dist[i[ok], j[ok]] + max_epipolar_px * off_plane[ok] / PLANE_TOLERANCE_MM
        )
    finite = np.isfinite(cost)
    rows, cols = linear_sum_assignment(np.where(finite, cost, 1e12))
    keep = finite[rows, cols]
    rows, cols = rows[keep], cols[keep]
    return Matches(
        np.column_stack([rows, cols]).astype(np.intp),
        dist[rows, cols],
        (np.setdiff1d(np.arange(len(first)), rows), np.setdiff1d(np.arange(len(second)), cols)),
    )


def circle_images(
    camera: PosedCamera, centre: np.ndarray, normal: np.ndarray, radius: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """The images of circles centre (N, 3) ref, unit normal (3,), radius (N,) mm in an ideal
    camera (intrinsics, R_cam_ref, t_cam_ref): their conics (N, 3, 3) (x^T C x = 0 for ideal
    pixels x, homogeneous; negative inside, for either sign of x) and the homographies
    H (N, 3, 3) from
    circle-plane coordinates (u, v axes, origin at the centre) to the image.

    H = K [R u, R v, R c + t] maps the circle's conic diag(1, 1, -r^2) to
    H^-T diag(1, 1, -r^2) H^-1 in the image, exactly.
    """
    cam, R, t = camera
    K = cam.camera_matrix
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    c = np.atleast_2d(centre)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(c),))
    H = np.empty((len(c), 3, 3))
    H[:, :, 0] = K @ R @ u
    H[:, :, 1] = K @ R @ v
    H[:, :, 2] = (c @ R.T + t) @ K.T
    Hinv = np.linalg.inv(H)
    C0 = np.zeros((len(c), 3, 3))
    C0[:, 0, 0] = C0[:, 1, 1] = 1.0
    C0[:, 2, 2] = -(r**2)
    return np.einsum("nji,njk,nkl->nil", Hinv, C0, Hinv), H  # H^-T C0 H^-1


def circle_centre_offset(
    camera: PosedCamera, centre: np.ndarray, normal: np.ndarray, radius: np.ndarray | float
) -> np.ndarray:
    """(N, 2) px: centre of the image (an ellipse) of each circle minus the image of its
    centre, for circles centre (N, 3) ref, unit normal (3,), radius (N,) mm, in an ideal
    camera (intrinsics, R_cam_ref, t_cam_ref)."""
    C, H = circle_images(camera, centre, normal, radius)
    ellipse_centre = -np.linalg.solve(C[:, :2, :2], C[:, :2, 2:3])[..., 0]
    image_of_centre = H[:, :2, 2] / H[:, 2:3, 2]
    return ellipse_centre - image_of_centre


@dataclass(frozen=True, eq=False)
class StereoHoles:
    """Matched holes in 3-D.

    centres: (N, 3) ref mm; covariances: (N, 3, 3) mm^2, from the ellipse-centre
    covariances; diameters, diameter_std: (N,) mm (NaN where a view gave no rim);
    normal: (3,) unit normal of the holes' plane, towards the cameras; residual_px: (N,)
    RMS reprojection error of the corrected centres; correction_px: (N, 2, 2) the
    perspective offset subtracted from each view's ellipse centre; pairs: (N, 2) indices
    into the two views' holes. Checks of the stated uncertainty, per hole (N,):
    reprojection_chi2, the reprojection residuals against the ellipse centres' covariances
    (1 degree of freedom: 4 coordinates, 3 unknowns); radius_chi2, the two views' radii on
    the plane against their standard deviations (1 degree of freedom; NaN where a view gave
    none).
    """

    centres: np.ndarray
    covariances: np.ndarray
    diameters: np.ndarray
    diameter_std: np.ndarray
    normal: np.ndarray
    residual_px: np.ndarray
    correction_px: np.ndarray
    pairs: np.ndarray
    reprojection_chi2: np.ndarray
    radius_chi2: np.ndarray


def holes_plane_normal(pair: StereoPair, centres: np.ndarray) -> np.ndarray:
    """Unit normal (3,) ref of the plane through hole centres (N, 3), towards the cameras;
    with fewer than 3 holes, or holes in a line, the reference camera's viewing axis
    reversed (the holes face the rig)."""
    cam_ref = -pair.first[1].T @ pair.first[2]
    try:
        n = fit_plane(centres).normal if len(centres) >= 4 else _three_point_normal(centres)
    except DegenerateFit:
        n = -pair.first[1][2]
    mean = centres.mean(axis=0)
    return n if n @ (cam_ref - mean) > 0 else -n


def _three_point_normal(points: np.ndarray) -> np.ndarray:
    if len(points) < 3:
        raise DegenerateFit("fewer than 3 holes: no plane through them")
    n = np.cross(points[1] - points[0], points[2] - points[0])
    if np.linalg.norm(n) < 1e-9 * np.ptp(points, axis=0).max() ** 2:
        raise DegenerateFit("holes in a line: no plane through them")
    return n / np.linalg.norm(n)


def rays_on_plane(
    camera: PosedCamera, ideal_px: np.ndarray, point: np.ndarray, normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the camera's rays through ideal pixels (N, 2) meet the plane through ``point``
    (3,) with unit ``normal``, both in the reference frame: (N, 2) mm coordinates about
    ``point`` along the plane's axes u and v (3,), returned with them."""
    cam, R, t = camera
    rays = np.column_stack([ideal_px, np.ones(len(ideal_px))]) @ np.linalg.inv(cam.camera_matrix).T
    rays = rays @ R  # ref directions from the camera centre
    origin = camera_centre(R, t)
    depth = ((point - origin) @ normal) / (rays @ normal)
    on_plane = origin + depth[:, None] * rays - point
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    return np.column_stack([on_plane @ u, on_plane @ v]), u, v


def _radii_on_plane(
    pair: StereoPair,
    views: tuple[Sequence[HoleView], Sequence[HoleView]],
    pairs: np.ndarray,
    centres: np.ndarray,
    normal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per hole (N,): the radius (mm) of the circles fitted to each view's rim points
    back-projected onto the hole's plane, averaged over the views, its standard deviation
    from the fits (NaN where no view has a rim), and the chi-square (1 degree of freedom)
    of the two views' radii against their standard deviations (NaN unless both have one)."""
    radius = np.full(len(centres), np.nan)
    std = np.full(len(centres), np.nan)
    chi2 = np.full(len(centres), np.nan)
    for n, (c, idx) in enumerate(zip(centres, pairs, strict=True)):
        r, var = [], []
        for (cam, R, t), hole in zip(
            pair.cameras, (views[0][idx[0]], views[1][idx[1]]), strict=True
        ):
            rim = hole.rim_ideal
            if len(rim) < MIN_DIAMETER_POINTS:
                continue
            on_plane, _, _ = rays_on_plane((cam, R, t), rim, c, normal)
            # 1e-9 of the radius is far below any use; 1e-12 can stall on rounding
            fit = fit_circle(on_plane, tol=1e-9)
            r.append(fit.radius)
            var.append(fit.covariance[2, 2] * correlation_factor(fit.residuals))
        if r:
            radius[n] = np.mean(r)
            std[n] = np.sqrt(np.sum(var)) / len(r)
        if len(r) == 2:
            chi2[n] = (r[0] - r[1]) ** 2 / (var[0] + var[1])
    return radius, std, chi2


def triangulate_holes(
    pair: StereoPair,
    first: Sequence[HoleView],
    second: Sequence[HoleView],
    matches: Matches,
    correct_perspective: bool = True,
) -> StereoHoles:
    """3-D centres, covariances and diameters of the matched holes.

    Each round triangulates the (corrected) ellipse centres with their covariances, fits
    the holes' plane, measures each radius on it and recomputes the perspective offsets.
    The diameter's uncertainty adds, to the circle fits', the depth's share (a radius
    scales with the distance at which it is seen).
    """
    if len(matches.pairs) == 0:
        raise InvalidInput("no matched holes to triangulate")
    views = (first, second)
    ellipses = [[views[k][i].ellipse for i in matches.pairs[:, k]] for k in range(2)]
    observed = np.stack([np.array([e.centre for e in es]) for es in ellipses])  # (2, N, 2)
    cov = np.stack([np.array([e.covariance[:2, :2] for e in es]) for es in ellipses])
    correction = np.zeros_like(observed)
    radius = np.array(
        [
            np.mean(
                [
                    np.sqrt(e.a * e.b) / c[0].camera_matrix[0, 0]
                    for e, c in zip(pe, pair.cameras, strict=True)
                ]
            )
            for pe in zip(*ellipses, strict=True)
        ]
    )  # radius over depth, until the first triangulation gives depths
    for round_ in range(CORRECTION_ROUNDS + 1 if correct_perspective else 1):
        tri = triangulate(list(observed - correction), pair.cameras, point_covariances=cov)
        normal = holes_plane_normal(pair, tri.points)
        if round_ == 0:
            radius = radius * np.linalg.norm(
                tri.points - (-pair.first[1].T @ pair.first[2]), axis=1
            )
        last = round_ == (CORRECTION_ROUNDS if correct_perspective else 0)
        if round_ == 0 or last:  # the corrections' radii need no update in between
            measured, radius_std, radius_chi2 = _radii_on_plane(
                pair, views, matches.pairs, tri.points, normal
            )
            radius = np.where(np.isfinite(measured), measured, radius)
        if round_ < CORRECTION_ROUNDS and correct_perspective:
            correction = np.stack(
                [circle_centre_offset(cam, tri.points, normal, radius) for cam in pair.cameras]
            )
    cam_centre = -pair.first[1].T @ pair.first[2]
    distance = np.linalg.norm(tri.points - cam_centre, axis=1)
    along = (tri.points - cam_centre) / distance[:, None]
    depth_var = np.einsum("ni,nij,nj->n", along, tri.covariances, along)
    diameter_std = 2 * np.sqrt(radius_std**2 + radius**2 * depth_var / distance**2)
    whitened = np.linalg.solve(cov, tri.residuals[..., None])[..., 0]
    return StereoHoles(
        centres=tri.points,
        covariances=tri.covariances,
        diameters=np.where(np.isfinite(measured), 2 * radius, np.nan),
        diameter_std=diameter_std,
        normal=normal,
        residual_px=np.sqrt(np.mean(tri.residuals**2, axis=(0, 2))),
        correction_px=correction.transpose(1, 0, 2),
        pairs=matches.pairs,
        reprojection_chi2=np.sum(tri.residuals * whitened, axis=(0, 2)),
        radius_chi2=radius_chi2,
    )
