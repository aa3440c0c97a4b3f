"""Multi-camera calibration as one bundle adjustment: every camera's intrinsics, the further
cameras' poses in the first camera's frame and every shot's board pose, solved together from
all the board views (scipy's least_squares on the reprojection residuals, with the exact
Jacobian of OpenCV's projection).

Pairwise stereo calibrations fix each camera's intrinsics and solve one pair at a time, so
three pairs of a three-camera rig need not close (the loop closure measures by how much);
the bundle shares each board pose between all the cameras that saw it, so its poses close
by construction and a view seen by all three cameras constrains all of them. It starts from
the cameras' own calibrations and the pairwise poses, which stay as its checks.

The joint covariance is the inverse normal matrix with the board poses marginalised (Schur
complement), scaled by the residual variance; where a camera's own leave-one-view-out check
found its formal sigmas too small (measurement.calibration.cross_check), that camera's
parameters are scaled by the same factors, their correlations kept.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from measurement.calibration.board_order import counted_from_the_other_end
from measurement.calibration.covariance import projection_jacobians
from measurement.calibration.mono import MonoCalibration, RejectedView, View
from measurement.camera import CameraIntrinsics, CameraPose
from measurement.errors import DegenerateFit, InvalidInput
from measurement.pose import Pose

# an observation whose reprojection from the starting poses is this far above the others'
# (a board moved between the cameras' images, a mixed-up pair) is left out
OUTLIER_FACTOR, OUTLIER_FLOOR_PX = 4.0, 1.0
MIN_SHARED_SHOTS = 3  # a further camera needs this many shots seen by another camera too


@dataclass(frozen=True, eq=False)
class BundleAdjustment:
    """intrinsics by role, each with its covariance; poses: each further camera in the first
    camera's frame, with the joint covariance of its pose and the two cameras' parameters
    (CameraPose's layout); covariance over ``parameters`` ("role.fx", ..., "role.rx", "role.tz"
    for the further cameras' rotation-vector and translation), board poses marginalised;
    rms over all observations and by camera (px); shots: board poses solved; rejected: the
    observations left out; reordered: views of a centrosymmetric board counted from the
    other end to agree with the first camera that saw the shot."""

    intrinsics: dict[str, CameraIntrinsics]
    poses: dict[str, CameraPose]
    covariance: np.ndarray
    parameters: tuple[str, ...]
    rms: float
    camera_rms: dict[str, float]
    shots: int
    rejected: tuple[RejectedView, ...] = ()
    reordered: tuple[str, ...] = ()

    def std(self, role: str) -> dict[str, float]:
        """Standard deviations of one camera's parameters (and pose, for a further one)."""
        prefix = f"{role}."
        return {
            name.removeprefix(prefix): float(np.sqrt(self.covariance[i, i]))
            for i, name in enumerate(self.parameters)
            if name.startswith(prefix)
        }


@dataclass(frozen=True, eq=False)
class _Observation:
    role: str
    shot: int
    object_points: np.ndarray
    image_points: np.ndarray


class _Problem:
    """The parameter vector [intrinsics by camera | further camera poses | board poses] and
    the residuals (projected - observed, px) with their Jacobian."""

    def __init__(
        self,
        roles: Sequence[str],
        cameras: Mapping[str, CameraIntrinsics],
        observations: Sequence[_Observation],
        shots: int,
        tied: Mapping[str, bool],
    ) -> None:
        self.roles, self.cameras, self.observations = list(roles), cameras, observations
        # a camera calibrated with its aspect ratio held keeps it: fy follows fx
        self.tied = {r: tied.get(r, False) for r in roles}
        self.free = {
            r: tuple(p for p in cameras[r].covariance_params if not (self.tied[r] and p == "fy"))
            for r in roles
        }
        self.slices: dict[str, slice] = {}
        at = 0
        for r in roles:
            self.slices[r] = slice(at, at + len(self.free[r]))
            at += len(self.free[r])
        for r in roles[1:]:
            self.slices[f"pose:{r}"] = slice(at, at + 6)
            at += 6
        self.n_camera = at
        self.n = at + 6 * shots
        self.rows = 2 * sum(len(o.object_points) for o in observations)
        self._memo: tuple[bytes, np.ndarray, np.ndarray] | None = None

    def names(self) -> tuple[str, ...]:
        names = [f"{r}.{p}" for r in self.roles for p in self.free[r]]
        names += [f"{r}.{p}" for r in self.roles[1:] for p in ("rx", "ry", "rz", "tx", "ty", "tz")]
        return tuple(names)

    def pack(self, poses: Mapping[str, Pose], boards: Sequence[Pose]) -> np.ndarray:
        x = np.zeros(self.n)
        for r in self.roles:
            x[self.slices[r]] = self.cameras[r].parameters(self.free[r])
        for r in self.roles[1:]:
            x[self.slices[f"pose:{r}"]] = _vector(poses[r])
        for k, b in enumerate(boards):
            x[self.n_camera + 6 * k : self.n_camera + 6 * k + 6] = _vector(b)
        return x

    def camera(self, x: np.ndarray, role: str) -> CameraIntrinsics:
        values = x[self.slices[role]]
        if not self.tied[role]:
            return self.cameras[role].with_parameters(self.free[role], values)
        K = self.cameras[role].camera_matrix
        fy = values[list(self.free[role]).index("fx")] * K[1, 1] / K[0, 0]
        return self.cameras[role].with_parameters((*self.free[role], "fy"), np.append(values, fy))

    def expanded(self, cov: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
        """The covariance over the cameras' block with each tied camera's fy put back after
        its fx (wholly correlated with it), and the names."""
        rows, names = [], []
        eye = np.eye(self.n_camera)
        for name, row in zip(self.names(), eye, strict=True):
            rows.append(row)
            names.append(name)
            role, param = name.split(".", 1)
            if param == "fx" and self.tied[role]:
                K = self.cameras[role].camera_matrix
                rows.append(row * K[1, 1] / K[0, 0])
                names.append(f"{role}.fy")
        T = np.array(rows)
        return T @ cov @ T.T, tuple(names)

    def pose(self, x: np.ndarray, role: str) -> Pose:
        v = x[self.slices[f"pose:{role}"]]
        return Pose(cv2.Rodrigues(v[:3])[0], v[3:])

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1], self._memo[2]
        cams = {r: self.camera(x, r) for r in self.roles}
        res, J = np.zeros(self.rows), np.zeros((self.rows, self.n))
        row = 0
        for o in self.observations:
            b = self.n_camera + 6 * o.shot
            rb, tb = x[b : b + 3].reshape(3, 1), x[b + 3 : b + 6].reshape(3, 1)
            if o.role == self.roles[0]:
                rv, tv, d_board, d_cam = rb, tb, np.eye(6), None
            else:
                pose = x[self.slices[f"pose:{o.role}"]]
                rv, tv, *d = cv2.composeRT(rb, tb, pose[:3].reshape(3, 1), pose[3:].reshape(3, 1))
                dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = d
                d_board = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])
                d_cam = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])
            proj, Ji, Jp = projection_jacobians(
                o.object_points, rv, tv, cams[o.role], self.free[o.role], self.tied[o.role]
            )
            rows = slice(row, row + 2 * len(o.object_points))
            res[rows] = (proj - o.image_points).ravel()
            J[rows, self.slices[o.role]] = Ji
            J[rows, b : b + 6] = Jp @ d_board
            if d_cam is not None:
                J[rows, self.slices[f"pose:{o.role}"]] = Jp @ d_cam
            row = rows.stop
        self._memo = (key, res, J)
        return res, J


def _vector(pose: Pose) -> np.ndarray:
    return np.concatenate([cv2.Rodrigues(np.asarray(pose.R))[0].ravel(), pose.t])


def _own_pose(cal: MonoCalibration, name: str) -> Pose:
    k = cal.views.index(name)
    return Pose(cal.R_cam_board[k], cal.t_cam_board[k])


def _reprojection_rms(view: View, board_in_cam: Pose, camera: CameraIntrinsics) -> float:
    proj = cv2.projectPoints(
        view.object_points,
        cv2.Rodrigues(np.asarray(board_in_cam.R))[0],
        board_in_cam.t,
        camera.camera_matrix,
        camera.dist_coeffs,
    )[0].reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum((proj - view.image_points) ** 2, axis=1))))


def _observations(
    roles: Sequence[str],
    views: Mapping[str, Mapping[str, View]],
    cameras: Mapping[str, MonoCalibration],
    poses: Mapping[str, Pose],
    board: np.ndarray | None,
) -> tuple[list[_Observation], list[Pose], list[RejectedView], list[str]]:
    """Each view as an observation of its shot's board pose (in the first camera's frame,
    from the camera the shot's other views agree with best), outliers against those
    starting poses left out."""
    to_first = {
        r: poses[r].inverse() if r in poses else Pose(np.eye(3), np.zeros(3)) for r in roles
    }
    keys = sorted({k for r in roles for k in views[r]})
    boards: list[Pose] = []
    candidates: list[tuple[_Observation, str, float]] = []
    reordered: list[str] = []
    for key in keys:
        seen = [r for r in roles if key in views[r]]
        # the shot's board pose from the camera whose view the others agree with best (its
        # own image may be the odd one out; of two views, neither can tell which)
        ref, in_first = min(
            ((r, to_first[r].compose(_own_pose(cameras[r], views[r][key].name))) for r in seen),
            key=lambda c: float(
                np.median(
                    [
                        _reprojection_rms(
                            views[o][key],
                            poses[o].compose(c[1]) if o in poses else c[1],
                            cameras[o].intrinsics,
                        )
                        for o in seen
                        if o != c[0] or len(seen) == 1
                    ]
                )
            ),
        )
        shot = len(boards)
        boards.append(in_first)
        for r in seen:
            v = views[r][key]
            in_cam = poses[r].compose(in_first) if r in poses else in_first
            err = _reprojection_rms(v, in_cam, cameras[r].intrinsics)
            if board is not None and r != ref:
                turned = counted_from_the_other_end(v, board)
                err_turned = _reprojection_rms(turned, in_cam, cameras[r].intrinsics)
                if err_turned < err:
                    v, err = turned, err_turned
                    reordered.append(v.name)
            candidates.append((_Observation(r, shot, v.object_points, v.image_points), v.name, err))
    errors = np.array([e for *_, e in candidates])
    limit = max(OUTLIER_FACTOR * float(np.median(errors)), OUTLIER_FLOOR_PX)
    kept, rejected = [], []
    for obs, name, err in candidates:
        if err <= limit:
            kept.append(obs)
        else:
            rejected.append(
                RejectedView(
                    name,
                    "pair_mismatch",
                    f"reprojects {err:.2f} px from the board pose the other cameras saw in this "
                    f"shot (median {np.median(errors):.2f} px): the board moved between the "
                    "images, or the image belongs to another shot",
                )
            )
    return kept, boards, rejected, reordered


def bundle_adjust(
    roles: Sequence[str],
    views: Mapping[str, Mapping[str, View]],
    cameras: Mapping[str, MonoCalibration],
    poses: Mapping[str, Pose],
    board: np.ndarray | None = None,
) -> BundleAdjustment:
    """roles: the first is the reference camera; views: by role, the views each camera's
    calibration kept, by shot key (the points as solved); cameras: each camera's own
    calibration (pinhole models, with covariance); poses: each further camera in the first
    camera's frame (x_cam = R x_first + t), the starting point (the pairwise calibrations);
    board: all the target's points where it is centrosymmetric (a camera may have counted a
    shot's points from the other end)."""
    for r in roles:
        if cameras[r].intrinsics.model != "pinhole" or cameras[r].intrinsics.covariance is None:
            raise InvalidInput(f"camera '{r}': the bundle adjustment takes pinhole lenses")
    observations, boards, rejected, reordered = _observations(roles, views, cameras, poses, board)
    seen_by = [{o.role for o in observations if o.shot == k} for k in range(len(boards))]
    for r in roles[1:]:
        shared = sum(r in s and len(s) > 1 for s in seen_by)
        if shared < MIN_SHARED_SHOTS:
            raise DegenerateFit(
                f"camera '{r}' shares {shared} shots with the other cameras "
                f"(at least {MIN_SHARED_SHOTS} needed for the bundle adjustment)"
            )
    problem = _Problem(
        roles,
        {r: cameras[r].intrinsics for r in roles},
        observations,
        len(boards),
        {r: cameras[r].options.fix_aspect_ratio for r in roles},
    )
    fit = least_squares(
        lambda x: problem.evaluate(x)[0],
        problem.pack(poses, boards),
        jac=lambda x: problem.evaluate(x)[1],
        method="trf",
        x_scale="jac",
        xtol=1e-12,
        ftol=1e-12,
    )
    x = fit.x
    res, J = problem.evaluate(x)
    dof = problem.rows - problem.n
    if dof <= 0:
        raise DegenerateFit("the bundle adjustment has more unknowns than observations")
    s2 = float(res @ res) / dof
    N = J.T @ J
    a, b = slice(0, problem.n_camera), slice(problem.n_camera, problem.n)
    schur = N[a, a] - N[a, b] @ np.linalg.solve(N[b, b], N[b, a])
    cov = s2 * np.linalg.inv(schur)
    cov = (cov + cov.T) / 2  # symmetric to its rounding
    grow = np.ones(problem.n_camera)
    for r in roles:
        grow[problem.slices[r]] = [_grown(cameras[r], p) for p in problem.free[r]]
    cov, names = problem.expanded(cov * np.outer(grow, grow))
    at = {name: k for k, name in enumerate(names)}

    def block(role: str, params: Sequence[str]) -> list[int]:
        return [at[f"{role}.{p}"] for p in params]

    intrinsics = {}
    for r in roles:
        cam = problem.camera(x, r)
        params = cameras[r].intrinsics.covariance_params
        idx = block(r, params)
        intrinsics[r] = CameraIntrinsics(
            cam.camera_matrix,
            cam.dist_coeffs,
            cam.width,
            cam.height,
            cam.model,
            cov[np.ix_(idx, idx)],
            params,
        )
    first = roles[0]
    camera_poses = {}
    for r in roles[1:]:
        idx = [
            *block(r, ("rx", "ry", "rz", "tx", "ty", "tz")),
            *block(first, intrinsics[first].covariance_params),
            *block(r, intrinsics[r].covariance_params),
        ]
        pose = problem.pose(x, r)
        camera_poses[r] = CameraPose(first, pose.R, pose.t, cov[np.ix_(idx, idx)])
    sq = res.reshape(-1, 2)
    per_obs = np.repeat(
        [o.role for o in observations], [len(o.object_points) for o in observations]
    )
    return BundleAdjustment(
        intrinsics,
        camera_poses,
        cov,
        names,
        float(np.sqrt(np.mean(np.sum(sq**2, axis=1)))),
        {r: float(np.sqrt(np.mean(np.sum(sq[per_obs == r] ** 2, axis=1)))) for r in roles},
        len(boards),
        tuple(rejected),
        tuple(reordered),
    )


def _grown(cal: MonoCalibration, name: str) -> float:
    """How much the camera's own cross-check raised the sigma of one parameter (1: not)."""
    jack = cal.jackknife
    if jack is None or not jack.disagrees or jack.formal_std.get(name, 0.0) <= 0:
        return 1.0
    return max(cal.std.get(name, 0.0) / jack.formal_std[name], 1.0)
