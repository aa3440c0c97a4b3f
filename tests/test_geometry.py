"""Triangulation, rigid alignment (Kabsch / Umeyama) and ICP against synthetic truth; stated
covariances against the scatter of many noisy solves."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from measurement.camera import CameraIntrinsics, project_points
from measurement.errors import DegenerateFit, InvalidInput
from measurement.geometry import PosedCamera, RigidTransform, icp, rigid_transform, triangulate
from measurement.synthetic.cameras import IMX178, RigCamera, look_at, make_intrinsics, stereo_pair


def _posed(camera: RigCamera) -> PosedCamera:
    """The rig's R_world_cam, t_world_cam turned into (intrinsics, R_cam_world, t_cam_world)."""
    R = camera.R_world_cam.T
    return camera.intrinsics, R, -R @ camera.t_world_cam


def _cameras() -> list[PosedCamera]:
    """A converging stereo pair 200 mm apart at 800 mm, with distortion, and a third, fisheye
    camera looking from the side: together they see the 120 mm cube round the origin."""
    pinhole = make_intrinsics(IMX178, 16.0, (-0.12, 0.05, 5e-4, -3e-4, 0.0), scale=0.5)
    left, right = stereo_pair(pinhole, 200.0, np.zeros(3), 800.0, convergence_deg=10.0)
    fisheye = make_intrinsics(IMX178, 8.0, (0.02, -0.01, 1e-3, 0.0), model="fisheye", scale=0.5)
    R, t = look_at(np.array([0.0, -450.0, 600.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]))
    return [_posed(c) for c in (left, right, RigCamera("side", fisheye, R, t))]


def _observe(points: np.ndarray, cameras: list[PosedCamera]) -> list[np.ndarray]:
    return [project_points(points @ R.T + t, cam) for cam, R, t in cameras]


def _variances(covariances: np.ndarray) -> np.ndarray:
    """(..., P, P) -> (..., P) diagonals."""
    return np.diagonal(covariances, axis1=-2, axis2=-1)


class TestTriangulate:
    points = np.random.default_rng(0).uniform(-60, 60, (40, 3))

    @pytest.mark.parametrize("n_cameras", [2, 3])
    def test_exact_points_and_shapes(self, n_cameras: int) -> None:
        cameras = _cameras()[:n_cameras]
        result = triangulate(_observe(self.points, cameras), cameras, sigma_px=0.2)
        assert result.points.shape == (40, 3) and result.covariances.shape == (40, 3, 3)
        assert result.residuals.shape == (n_cameras, 40, 2)
        assert np.abs(result.points - self.points).max() < 1e-9  # mm
        assert result.residual_rms < 1e-9  # px

    @pytest.mark.parametrize("n_cameras", [2, 3])
    def test_covariance_matches_monte_carlo(self, n_cameras: int) -> None:
        rng = np.random.default_rng(1)
        cameras, sigma = _cameras()[:n_cameras], 0.3
        exact = _observe(self.points, cameras)
        estimates = np.array(
            [
                triangulate(
                    [u + rng.normal(0, sigma, u.shape) for u in exact], cameras, sigma_px=sigma
                ).points
                for _ in range(300)
            ]
        )  # (300, N, 3)
        cov = triangulate(exact, cameras, sigma_px=sigma).covariances
        ratio = estimates.std(axis=0) / np.sqrt(_variances(cov))
        assert np.all((ratio > 0.8) & (ratio < 1.25)), (ratio.min(), ratio.max())
        # the full 3x3 shape too: squared Mahalanobis distances average 3
        err = estimates - self.points
        mahalanobis2 = np.einsum("tni,nij,tnj->tn", err, np.linalg.inv(cov), err)
        assert abs(mahalanobis2.mean() - 3) < 0.1
        # the reprojection residuals keep 2K - 3 of the 2K noise components per point
        noisy = triangulate(
            [u + rng.normal(0, sigma, u.shape) for u in exact], cameras, sigma_px=sigma
        )
        expected = sigma * np.sqrt((2 * n_cameras - 3) / (2 * n_cameras))
        assert abs(noisy.residual_rms / expected - 1) < 0.15

    def test_point_behind_a_camera_is_refused(self) -> None:
        # two distortion-free cameras facing each other along Z, 1000 mm apart
        K = np.array([[1000.0, 0.0, 320.0], [0.0, 1000.0, 240.0], [0.0, 0.0, 1.0]])
        cam = CameraIntrinsics(K, np.zeros(5), 640, 480)
        flip = np.diag([1.0, -1.0, -1.0])  # R_cam_world of the camera looking down -Z
        cameras = [(cam, np.eye(3), np.zeros(3)), (cam, flip, flip @ -np.array([0, 0, 1000.0]))]
        beyond = np.array([[100.0, 50.0, 1500.0]])  # in front of the first, behind the second
        with pytest.raises(InvalidInput, match="behind camera 1"):
            triangulate(_observe(beyond, cameras), cameras, sigma_px=0.2)

    def test_nearly_parallel_rays_are_refused(self) -> None:
        cam, R, t = _cameras()[0]
        beside = (cam, R, t + np.array([0.5, 0.0, 0.0]))  # 0.5 mm baseline at 800 mm: 0.04 deg
        cameras = [(cam, R, t), beside]
        with pytest.raises(DegenerateFit, match="nearly parallel"):
            triangulate(_observe(self.points, cameras), cameras, sigma_px=0.2)

    def test_mismatched_inputs_are_refused(self) -> None:
        cameras = _cameras()
        uv = _observe(self.points, cameras)
        with pytest.raises(InvalidInput, match="at least 2 cameras"):
            triangulate(uv[:1], cameras[:1], sigma_px=0.2)
        with pytest.raises(InvalidInput, match="point sets"):
            triangulate(uv[:2], cameras, sigma_px=0.2)
        with pytest.raises(InvalidInput, match="same N"):
            triangulate([uv[0], uv[1][:-1]], cameras[:2], sigma_px=0.2)
        with pytest.raises(InvalidInput, match="proper rotation"):
            cam, R, t = cameras[1]
            triangulate(uv[:2], [cameras[0], (cam, -R, t)], sigma_px=0.2)
        with pytest.raises(InvalidInput, match="sigma_px"):
            triangulate(uv, cameras, sigma_px=0.0)


def _rotation_error(R_fit: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """Left rotation vector (3,) rad, or angle (1,) rad in 2-D, taking R_true to R_fit."""
    dR = R_fit @ R_true.T
    if len(dR) == 2:
        return np.array([np.arctan2(dR[1, 0], dR[0, 0])])
    return Rotation.from_matrix(dR).as_rotvec()


class TestRigidTransform:
    rng = np.random.default_rng(2)
    source = rng.uniform(-50, 50, (40, 3))
    R = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
    t = np.array([10.0, -20.0, 300.0])
    target = source @ R.T + t

    def test_exact_transform_recovered(self) -> None:
        fit = rigid_transform(self.source, self.target)
        assert np.abs(fit.R_target_source - self.R).max() < 1e-12
        assert np.abs(fit.t_target_source - self.t).max() < 1e-10
        assert fit.scale == 1.0 and fit.residuals.shape == (40, 3) and fit.residual_rms < 1e-10
        assert fit.covariance.shape == (6, 6) and fit.inlier_count == 40
        assert np.abs(fit.apply(self.source) - self.target).max() < 1e-10

    def test_umeyama_recovers_scale(self) -> None:
        fit = rigid_transform(self.source, 2.5 * self.target, scale=True)
        assert abs(fit.scale - 2.5) < 1e-12 and np.abs(fit.R_target_source - self.R).max() < 1e-12
        assert np.abs(fit.t_target_source - 2.5 * self.t).max() < 1e-10
        assert fit.covariance.shape == (7, 7)

    def test_planar_points_and_mirrors_give_proper_rotations(self) -> None:
        flat = self.source * [1, 1, 0]  # coplanar: the SVD alone may return a reflection
        fit = rigid_transform(flat, flat @ self.R.T + self.t)
        assert np.abs(fit.R_target_source - self.R).max() < 1e-12
        mirrored = self.source * [-1, 1, 1]  # no rotation maps onto a mirror image
        fit = rigid_transform(self.source, mirrored)
        assert abs(np.linalg.det(fit.R_target_source) - 1) < 1e-12
        assert np.allclose(fit.R_target_source.T @ fit.R_target_source, np.eye(3), atol=1e-12)
        # and the best one: SciPy's Wahba solution on the centred points agrees
        best, _ = Rotation.align_vectors(
            mirrored - mirrored.mean(axis=0), self.source - self.source.mean(axis=0)
        )
        assert np.abs(fit.R_target_source - best.as_matrix()).max() < 1e-9

    def test_zero_weights_ignore_outliers(self) -> None:
        target = self.target.copy()
        target[:5] += 30.0
        weights = np.r_[np.zeros(5), np.ones(35)]
        fit = rigid_transform(self.source, target, weights=weights)
        assert np.abs(fit.R_target_source - self.R).max() < 1e-12

    @pytest.mark.parametrize("dim", [2, 3])
    def test_covariance_matches_monte_carlo_and_error_scales_with_noise(self, dim: int) -> None:
        rng = np.random.default_rng(3)
        source = self.source[:, :dim]
        R = (
            self.R
            if dim == 3
            else np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
        )
        t = self.t[:dim]
        target = source @ R.T + t
        rms_rotation = []
        for sigma in (0.05, 0.1):
            errors, covariances = [], []
            for _ in range(300):
                fit = rigid_transform(
                    source, target + rng.normal(0, sigma, target.shape), scale=True
                )
                errors.append(
                    np.r_[
                        _rotation_error(fit.R_target_source, R),
                        fit.t_target_source - t,
                        fit.scale - 1,
                    ]
                )
                covariances.append(fit.covariance)
            errors = np.array(errors)
            ratio = errors.std(axis=0) / np.sqrt(_variances(np.mean(covariances, axis=0)))
            assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
            rms_rotation.append(np.sqrt(np.mean(np.sum(errors[:, : 2 * dim - 3] ** 2, axis=1))))
        assert 1.7 < rms_rotation[1] / rms_rotation[0] < 2.3

    def test_bad_inputs_are_refused(self) -> None:
        line = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
        with pytest.raises(DegenerateFit, match="collinear"):
            rigid_transform(line, line @ self.R.T)
        with pytest.raises(DegenerateFit, match="at least 3"):
            rigid_transform(self.source[:2], self.target[:2])
        with pytest.raises(InvalidInput, match="row for row"):
            rigid_transform(self.source, self.target[:-1])
        with pytest.raises(InvalidInput, match="weights"):
            rigid_transform(self.source, self.target, weights=-np.ones(40))
        with pytest.raises(InvalidInput, match=r"\(N, 2\) or \(N, 3\)"):
            rigid_transform(np.zeros((5, 4)), np.zeros((5, 4)))


def _perturbed(
    truth: RigidTransform, about: np.ndarray, deg: float, mm: float, rng: np.random.Generator
) -> RigidTransform:
    """truth turned by deg about a random axis through ``about`` (D,), then shifted by mm."""
    dim = len(about)
    if dim == 3:
        axis = rng.normal(size=3)
        dR = Rotation.from_rotvec(np.deg2rad(deg) * axis / np.linalg.norm(axis)).as_matrix()
    else:
        c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
        dR = np.array([[c, -s], [s, c]])
    shift = rng.normal(size=dim)
    t = dR @ (truth.t_target_source - about) + about + mm * shift / np.linalg.norm(shift)
    return RigidTransform.from_pose(dR @ truth.R_target_source, t)


class TestIcp:
    rng = np.random.default_rng(4)
    # a bumpy 140 x 80 mm surface; the target scan covers x <= 100, the source x >= 40
    bumps, heights = rng.uniform([0, 0], [140, 80], (25, 2)), rng.uniform(-8, 8, 25)
    xy = rng.uniform([0, 0], [140, 80], (10000, 2))
    z = (heights * np.exp(-np.sum((xy[:, None] - bumps) ** 2, axis=2) / (2 * 8.0**2))).sum(axis=1)
    surface = np.column_stack([xy, z])
    target = surface[surface[:, 0] <= 100]
    seen_by_source = surface[surface[:, 0] >= 40]
    overlap = int(np.sum(seen_by_source[:, 0] <= 100))
    truth = RigidTransform.from_pose(
        Rotation.from_rotvec([0.2, -0.1, 0.4]).as_matrix(), np.array([30.0, -10.0, 5.0])
    )
    sigma = 0.01
    source = (seen_by_source - truth.t_target_source) @ truth.R_target_source + rng.normal(
        0, sigma, seen_by_source.shape
    )

    def _errors(self, fit: RigidTransform) -> tuple[float, float]:
        """Rotation error (deg) and translation error (mm) against the truth."""
        rotation = _rotation_error(fit.R_target_source, self.truth.R_target_source)
        return float(np.rad2deg(np.linalg.norm(rotation))), float(
            np.linalg.norm(fit.t_target_source - self.truth.t_target_source)
        )

    def test_converges_from_5_deg_5_mm_on_partial_overlap(self) -> None:
        initial = _perturbed(self.truth, self.seen_by_source.mean(axis=0), 5.0, 5.0, self.rng)
        start = np.abs(initial.apply(self.source) - self.seen_by_source).max()
        assert start > 7.0  # mm: the starting misalignment is real
        coarse = icp(self.source, self.target, initial, max_distance=1.0)
        rotation, translation = self._errors(coarse)
        assert rotation < 0.01 and translation < 0.02
        # the pairs across the overlap's edge (within 1 mm) are the only extra inliers
        assert self.overlap <= coarse.inlier_count < 1.02 * self.overlap
        # a tight second pass keeps exactly the overlap and reaches the noise floor
        fine = icp(self.source, self.target, coarse, max_distance=10 * self.sigma)
        assert fine.inlier_count == self.overlap
        assert abs(fine.residual_rms / (np.sqrt(3) * self.sigma) - 1) < 0.05
        err = np.r_[
            _rotation_error(fine.R_target_source, self.truth.R_target_source),
            fine.t_target_source - self.truth.t_target_source,
        ]
        assert np.all(np.abs(err) < 4 * np.sqrt(np.diag(fine.covariance))), err
        assert fine.residuals.shape == self.source.shape

    def test_planar_hole_pattern(self) -> None:
        """2-D stitching of a sparse hole pattern (holes about 11 mm apart) from 1 deg, 1 mm."""
        rng = np.random.default_rng(5)
        holes = rng.uniform(0, 200, (300, 2))
        R = np.array([[np.cos(1.0), -np.sin(1.0)], [np.sin(1.0), np.cos(1.0)]])
        truth = RigidTransform.from_pose(R, np.array([50.0, -20.0]))
        seen = holes[holes[:, 0] > 60]
        source = (seen - truth.t_target_source) @ R
        fit = icp(
            source,
            holes[holes[:, 0] < 160],
            _perturbed(truth, seen.mean(axis=0), 1.0, 1.0, rng),
            max_distance=3.0,
        )
        assert np.abs(fit.R_target_source - R).max() < 1e-9 and fit.residual_rms < 1e-9
        assert fit.inlier_count == np.sum(seen[:, 0] < 160)

    def test_too_few_pairs_in_reach_are_refused(self) -> None:
        far = RigidTransform.from_pose(np.eye(3), np.array([0.0, 0.0, 500.0]))
        with pytest.raises(DegenerateFit, match="within"):
            icp(self.source, self.target, far, max_distance=1.0)
