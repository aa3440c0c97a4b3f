"""Multi-view and point-set geometry: triangulation, rigid (Kabsch / Umeyama) alignment, ICP.

Transforms name their frames: ``R_a_b``, ``t_a_b`` map b-frame points into frame a,
x_a = R_a_b @ x_b + t_a_b. Lengths are in the units of the inputs (mm for cameras).
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from measurement.camera import CameraIntrinsics, project_points, undistort_points
from measurement.errors import DegenerateFit, InvalidInput, NotConverged
from measurement.pose import camera_centre, checked_rotation

PosedCamera = tuple[CameraIntrinsics, np.ndarray, np.ndarray]
"""(intrinsics, R_cam_world (3, 3), t_cam_world (3,)): x_cam = R_cam_world @ x_world + t."""


@dataclass(frozen=True, eq=False)
class Triangulated:
    """N world points seen by K cameras.

    points: (N, 3) world, mm; covariances: (N, 3, 3) world, mm^2, from the assumed image-point
    sigma; residuals: (K, N, 2) px, reprojection minus observation in each camera.
    """

    points: np.ndarray
    covariances: np.ndarray
    residuals: np.ndarray

    @property
    def residual_rms(self) -> float:
        """RMS reprojection error over all cameras and both image axes, px."""
        return float(np.sqrt(np.mean(self.residuals**2)))


def _checked_views(
    points_px: Sequence[np.ndarray], cameras: Sequence[PosedCamera]
) -> tuple[np.ndarray, list[PosedCamera]]:
    """Observations as one (K, N, 2) float64 array, poses checked, or InvalidInput."""
    if len(cameras) < 2:
        raise InvalidInput(f"triangulation needs at least 2 cameras, got {len(cameras)}")
    if len(points_px) != len(cameras):
        raise InvalidInput(f"{len(points_px)} point sets for {len(cameras)} cameras")
    obs = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in points_px]
    if len({len(o) for o in obs}) != 1 or len(obs[0]) == 0:
        raise InvalidInput(f"every camera needs the same N > 0 points, got {[len(o) for o in obs]}")
    uv = np.stack(obs)
    if not np.isfinite(uv).all():
        raise InvalidInput("image points must be finite")
    posed = [(cam, *checked_rotation(R, t, f"camera {k}")) for k, (cam, R, t) in enumerate(cameras)]
    return uv, posed


def _check_ray_angles(rays: np.ndarray, min_ray_angle_deg: float) -> None:
    """rays (K, N, 3) unit world directions; DegenerateFit where a point's widest pair of rays
    meets at less than min_ray_angle_deg."""
    cos = np.einsum("inx,jnx->nij", rays, rays)  # (N, K, K)
    widest = np.rad2deg(np.arccos(np.clip(cos.min(axis=(1, 2)), -1, 1)))  # (N,)
    bad = np.flatnonzero(widest < min_ray_angle_deg)
    if bad.size:
        i = bad[0]
        raise DegenerateFit(
            f"the rays to {bad.size} point(s) are nearly parallel (point {i}: {widest[i]:.3g} "
            f"deg, under {min_ray_angle_deg} deg): depth is undetermined; widen the baseline"
        )


def _check_in_front(points: np.ndarray, posed: list[PosedCamera]) -> None:
    """InvalidInput where a world point (N, 3) has no positive depth in some camera."""
    for k, (_, R, t) in enumerate(posed):
        behind = np.flatnonzero((points @ R[2] + t[2]) <= 0)
        if behind.size:
            raise InvalidInput(
                f"{behind.size} point(s) triangulate behind camera {k} (first: point "
                f"{behind[0]}): the correspondences or camera poses are wrong"
            )


def _linear_triangulation(xy: np.ndarray, posed: list[PosedCamera]) -> np.ndarray:
    """Inhomogeneous DLT: normalised image points xy (K, N, 2) -> world points (N, 3).

    Each view gives x (r3 . X + t3) = r1 . X + t1 and likewise for y; solved with the world
    origin moved to the mean camera centre (the right-hand sides stay of baseline size).
    """
    origin = np.mean([camera_centre(R, t) for _, R, t in posed], axis=0)
    rows, rhs = [], []
    for (_, R, t), x in zip(posed, xy, strict=True):
        t0 = t + R @ origin
        for axis in (0, 1):
            rows.append(x[:, axis, None] * R[2] - R[axis])  # (N, 3)
            rhs.append(t0[axis] - x[:, axis] * t0[2])  # (N,)
    A = np.stack(rows, axis=1)  # (N, 2K, 3)
    b = np.stack(rhs, axis=1)  # (N, 2K)
    AtA = np.einsum("nki,nkj->nij", A, A)
    Atb = np.einsum("nki,nk->ni", A, b)
    return np.linalg.solve(AtA, Atb[..., None])[..., 0] + origin


def _project_all(points: np.ndarray, posed: list[PosedCamera]) -> np.ndarray:
    """World points (M, 3) -> pixels (K, M, 2) in every camera, distortion applied."""
    return np.stack([project_points(points @ R.T + t, cam) for cam, R, t in posed])


def _reprojection_jacobian(
    points: np.ndarray, posed: list[PosedCamera], h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (K, N, 2) of world points (N, 3) and their derivatives (K, N, 2, 3), px/mm, by
    central differences of step h (N,) mm through project_points (any lens model)."""
    n = len(points)
    offsets = np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)])  # (7, 3)
    probes = points[None] + offsets[:, None] * h[None, :, None]  # (7, N, 3)
    uv = _project_all(probes.reshape(-1, 3), posed).reshape(len(posed), 7, n, 2)
    J = (uv[:, 1:4] - uv[:, 4:7]) / (2 * h[None, None, :, None])  # (K, 3, N, 2)
    return uv[:, 0], J.transpose(0, 2, 3, 1)


def _whitening(
    sigma_px: float | None, point_covariances: np.ndarray | None, shape: tuple[int, ...]
) -> np.ndarray:
    """(K, N, 2, 2) matrices W with W^T W = the inverse covariance of each observation."""
    if (sigma_px is None) == (point_covariances is None):
        raise InvalidInput("give either sigma_px or point_covariances")
    if point_covariances is None:
        if sigma_px is None or not sigma_px > 0:
            raise InvalidInput(f"sigma_px must be positive, got {sigma_px}")
        return np.broadcast_to(np.eye(2) / sigma_px, (*shape[:2], 2, 2))
    cov = np.asarray(point_covariances, dtype=np.float64)
    if cov.shape != (*shape[:2], 2, 2):
        raise InvalidInput(f"point_covariances must be {(*shape[:2], 2, 2)}, got {cov.shape}")
    try:
        L = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError as exc:
        raise InvalidInput("point_covariances must be positive definite") from exc
    return np.linalg.inv(L)  # (L^-1)^T L^-1 = cov^-1


def triangulate(
    points_px: Sequence[np.ndarray],
    cameras: Sequence[PosedCamera],
    *,
    sigma_px: float | None = None,
    point_covariances: np.ndarray | None = None,
    min_ray_angle_deg: float = 1.0,
    max_iter: int = 20,
    tol: float = 1e-10,
) -> Triangulated:
    """World points from their pixels in two or more calibrated, posed cameras.

    points_px: K arrays (N, 2), pixels, row n of each the same point; cameras: K
    (intrinsics, R_cam_world, t_cam_world). The pixels are undistorted, triangulated linearly
    (DLT) and refined per point by Gauss-Newton on the reprojection error in pixels, weighted
    by the inverse image-point covariance: the maximum-likelihood point for independent
    Gaussian image noise of sigma_px on both axes, or of covariance point_covariances
    (K, N, 2, 2) px^2 per observation (give one of the two); the covariances (N, 3, 3) follow
    from it. tol: the last step, relative to the point's distance from the nearest camera.

    Raises InvalidInput for mismatched inputs or a point behind a camera, DegenerateFit where
    the widest pair of rays to a point meets at under min_ray_angle_deg, NotConverged where
    the refinement does not settle in max_iter steps.
    """
    uv, posed = _checked_views(points_px, cameras)
    W = _whitening(sigma_px, point_covariances, uv.shape)
    xy = np.stack([undistort_points(o, cam) for o, (cam, _, _) in zip(uv, posed, strict=True)])
    if not np.isfinite(xy).all():
        raise InvalidInput("some pixels lie where the lens model cannot undistort them")
    rays = np.concatenate([xy, np.ones((*xy.shape[:2], 1))], axis=2)  # (K, N, 3) camera
    rays = np.stack([r @ R for r, (_, R, _) in zip(rays, posed, strict=True)])  # world
    _check_ray_angles(rays / np.linalg.norm(rays, axis=2, keepdims=True), min_ray_angle_deg)
    points = _linear_triangulation(xy, posed)
    _check_in_front(points, posed)
    centres = np.stack([camera_centre(R, t) for _, R, t in posed])  # (K, 3) world
    reach = np.linalg.norm(points[:, None] - centres[None], axis=2).min(axis=1)  # (N,) mm
    for _ in range(max_iter):
        projected, J = _reprojection_jacobian(points, posed, 1e-6 * reach)
        Jw = np.einsum("knab,knbi->knai", W, J)  # whitened (K, N, 2, 3)
        rw = np.einsum("knab,knb->kna", W, projected - uv)
        JTJ = np.einsum("knai,knaj->nij", Jw, Jw)  # (N, 3, 3)
        JTr = np.einsum("knai,kna->ni", Jw, rw)  # (N, 3)
        step = -np.linalg.solve(JTJ, JTr[..., None])[..., 0]
        points = points + step
        if np.all(np.linalg.norm(step, axis=1) <= tol * reach):
            break
    else:
        raise NotConverged(f"triangulation refinement did not settle in {max_iter} steps")
    _check_in_front(points, posed)
    return Triangulated(
        points=points,
        covariances=np.linalg.inv(JTJ),
        residuals=_project_all(points, posed) - uv,
    )


@dataclass(frozen=True, eq=False)
class RigidTransform:
    """x_target = scale * R_target_source @ x_source + t_target_source, in D = 2 or 3 dims.

    R_target_source: (D, D) proper rotation (det +1); t_target_source: (D,); scale: 1.0 unless
    estimated. residuals: (N, D) target minus mapped source, per source point (for ICP, to the
    target point it was last paired with); inliers: (N,) bool, the pairs the transform was
    fitted to. covariance: (P, P) from the inliers' residual scatter, of (rotation,
    translation[, scale]): rotation as a small left rotation R <- exp([w]x) R, w (3,) rad in
    3-D, one angle rad in 2-D; translation (D,); so P = 6 or 3, plus 1 with scale.
    """

    R_target_source: np.ndarray
    t_target_source: np.ndarray
    scale: float
    residuals: np.ndarray
    inliers: np.ndarray
    covariance: np.ndarray

    @classmethod
    def from_pose(
        cls, R_target_source: np.ndarray, t_target_source: np.ndarray, scale: float = 1.0
    ) -> "RigidTransform":
        """A given pose (a starting guess, a prior) in 2-D or 3-D: no pairs, and a covariance
        of NaN, for it is unknown."""
        dim = len(np.asarray(t_target_source).ravel())
        R, t = checked_rotation(R_target_source, t_target_source, "the pose", dim)
        n_params = dim * (dim + 1) // 2 + (scale != 1.0)
        return cls(
            R,
            t,
            float(scale),
            np.zeros((0, dim)),
            np.zeros(0, bool),
            np.full((n_params,) * 2, np.nan),
        )

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Source-frame points (M, D) -> target frame (M, D)."""
        p = np.asarray(points, dtype=np.float64)
        return self.scale * p @ self.R_target_source.T + self.t_target_source

    @property
    def inlier_count(self) -> int:
        return int(self.inliers.sum())

    @property
    def residual_rms(self) -> float:
        """RMS length of the inliers' residual vectors; NaN without pairs."""
        if not self.inliers.any():
            return float("nan")
        return float(np.sqrt(np.mean(np.sum(self.residuals[self.inliers] ** 2, axis=1))))


def _checked_points(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise InvalidInput(f"{name} must be (N, 2) or (N, 3), got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InvalidInput(f"{name} must be finite")
    return p


def _rotation_jacobian(m: np.ndarray) -> np.ndarray:
    """Derivative of w x m by a small left rotation w, for m (N, D) the mapped points less the
    translation: (N, 3, 3) in 3-D; (N, 2, 1), m turned by 90 degrees, in 2-D."""
    if m.shape[1] == 2:
        return np.stack([-m[:, 1], m[:, 0]], axis=1)[:, :, None]
    zero = np.zeros(len(m))
    # w x m = -[m]x w
    return -np.stack(
        [
            np.stack([zero, -m[:, 2], m[:, 1]], axis=1),
            np.stack([m[:, 2], zero, -m[:, 0]], axis=1),
            np.stack([-m[:, 1], m[:, 0], zero], axis=1),
        ],
        axis=1,
    )


def _fit_rigid(
    source: np.ndarray, target: np.ndarray, w: np.ndarray, with_scale: bool
) -> RigidTransform:
    """Weighted Kabsch / Umeyama on pairs (N, D), weights w (N,) >= 0 with a positive sum."""
    dim = source.shape[1]
    w = w / w.sum()
    mu_s, mu_t = w @ source, w @ target
    S, T = source - mu_s, target - mu_t
    U, sv, Vt = np.linalg.svd((T * w[:, None]).T @ S)  # (D, D) cross-covariance
    # 3-D needs rank 2: collinear points leave the spin about their line free
    if sv[0] == 0 or sv[dim - 2] <= 1e-9 * sv[0]:
        raise DegenerateFit(
            "the points are collinear or coincide: the rotation is undetermined"
            if dim == 3
            else "the points coincide: the rotation is undetermined"
        )
    E = np.ones(dim)
    E[-1] = np.sign(np.linalg.det(U) * np.linalg.det(Vt))  # a proper rotation, never a mirror
    R = (U * E) @ Vt
    scale = float(sv @ E / (w @ np.sum(S**2, axis=1))) if with_scale else 1.0
    t = mu_t - scale * R @ mu_s
    res = target - (scale * source @ R.T + t)
    # residual r = target - mapped; d(mapped) / d(rotation, translation[, scale])
    n = len(source)
    blocks = [_rotation_jacobian(scale * source @ R.T), np.broadcast_to(np.eye(dim), (n, dim, dim))]
    if with_scale:
        blocks.append((source @ R.T)[:, :, None])
    J = -np.concatenate(blocks, axis=2)  # (N, D, P)
    # weights scale out of s2 (J^T W J)^-1, so normalised ones serve
    s2 = float(w @ np.sum(res**2, axis=1)) / max(dim * np.count_nonzero(w) - J.shape[2], 1)
    cov = s2 * np.linalg.inv(np.einsum("n,nda,ndb->ab", w, J, J))
    return RigidTransform(R, t, scale, res, np.ones(n, dtype=bool), cov)


def rigid_transform(
    source: np.ndarray,
    target: np.ndarray,
    weights: np.ndarray | None = None,
    scale: bool = False,
) -> RigidTransform:
    """Least-squares rotation and translation (Kabsch), with scale (Umeyama) if asked, that
    map source points (N, D) onto their target points (N, D), row for row; D = 2 or 3.

    weights: (N,) >= 0, relative inverse variances of the pairs (default all 1). The rotation
    is always proper: mirrored data give the best rotation, not a reflection. Raises
    InvalidInput for mismatched shapes or bad weights, DegenerateFit for fewer than D points
    or points that leave the rotation free (collinear in 3-D, coincident in 2-D).
    """
    src, tgt = _checked_points(source, "source"), _checked_points(target, "target")
    if src.shape != tgt.shape:
        raise InvalidInput(f"source {src.shape} and target {tgt.shape} must pair row for row")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    if w.shape != (len(src),) or not np.isfinite(w).all() or np.any(w < 0) or w.sum() <= 0:
        raise InvalidInput("weights must be N finite, non-negative values with a positive sum")
    dim = src.shape[1]
    if np.count_nonzero(w) < dim:
        raise DegenerateFit(f"a {dim}-D rigid fit needs at least {dim} weighted points")
    return _fit_rigid(src, tgt, w, scale)


def icp(
    source: np.ndarray,
    target: np.ndarray,
    initial: RigidTransform | None = None,
    *,
    max_distance: float,
    max_iter: int = 100,
    tol: float = 1e-6,
) -> RigidTransform:
    """Point-to-point ICP: the rigid transform that lays source (N, D) onto target (M, D).

    Each round pairs every mapped source point with its nearest target point (k-d tree),
    keeps the pairs closer than max_distance (the overlap) and refits by Kabsch. initial:
    the starting source-to-target transform (default identity; only its pose is kept after
    the first round, the result has scale 1). Stops when no source point moves by more than
    tol (units of the points). The result's inliers are the pairs of the last round, its
    residuals run to each source point's last partner, and its covariance treats the pairs as
    true correspondences (optimistic where the clouds are sampled apart).

    Raises DegenerateFit when fewer than D pairs are within max_distance, NotConverged
    after max_iter rounds.
    """
    src, tgt = _checked_points(source, "source"), _checked_points(target, "target")
    dim = src.shape[1]
    if tgt.shape[1] != dim:
        raise InvalidInput(f"source is {dim}-D but target is {tgt.shape[1]}-D")
    if not max_distance > 0:
        raise InvalidInput(f"max_distance must be positive, got {max_distance}")
    if initial is not None and initial.R_target_source.shape != (dim, dim):
        raise InvalidInput(f"the initial transform is not {dim}-D")
    tree = cKDTree(tgt)
    mapped = src if initial is None else initial.apply(src)
    for _ in range(max_iter):
        dist, nearest = tree.query(mapped)
        inliers = dist <= max_distance
        if inliers.sum() < dim:
            raise DegenerateFit(
                f"only {inliers.sum()} source points lie within {max_distance} of the target: "
                "give a closer initial transform or a larger max_distance"
            )
        fit = _fit_rigid(src[inliers], tgt[nearest[inliers]], np.ones(inliers.sum()), False)
        moved = fit.apply(src)
        step = np.max(np.linalg.norm(moved - mapped, axis=1))
        mapped = moved
        if step <= tol:
            return RigidTransform(
                fit.R_target_source,
                fit.t_target_source,
                1.0,
                tgt[nearest] - mapped,
                inliers,
                fit.covariance,
            )
    raise NotConverged(f"ICP did not settle to {tol} in {max_iter} rounds")
