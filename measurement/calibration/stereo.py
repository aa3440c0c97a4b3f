"""Stereo calibration of a camera pair, rectification, and how well rows line up after it."""

from collections.abc import Sequence
from dataclasses import dataclass
from functools import reduce

import cv2
import numpy as np

from measurement.calibration.board_order import order_pairs
from measurement.calibration.covariance import stereo_pose_covariance
from measurement.calibration.mono import CRITERIA, MonoCalibration, RejectedView, View
from measurement.camera import CameraIntrinsics, rectify_points, undistort_points
from measurement.errors import DegenerateFit, InvalidInput
from measurement.pose import Pose, rotation_angle_deg

PAIR_OUTLIER_FACTOR = 4.0
PAIR_OUTLIER_FLOOR_PX = 1.0
MIN_PAIR_POINTS = 6  # target points both views share, for a pair to count


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """R, t: the second camera's pose in the first one's frame as x2 = R @ x1 + t (mm), i.e.
    R_c2_c1, t_c2_c1. Rectification R1, R2, P1, P2, Q as OpenCV's stereoRectify gives them.
    row_error_rms: RMS of y_left - y_right of the calibration points after rectification
    (x for a pair one above the other).
    pose_covariance: the joint covariance of (R, t) and both cameras' estimated parameters
    (measurement.calibration.covariance.stereo_pose_covariance); None for fisheye lenses.
    reordered: the pairs of a centrosymmetric board whose second view's points were counted
    from the other end (measurement.calibration.board_order)."""

    R: np.ndarray
    t: np.ndarray
    rms: float
    baseline_mm: float
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    row_error_rms: float
    pair_rms: dict[str, float]
    rejected: tuple[RejectedView, ...]
    pose_covariance: np.ndarray | None = None
    reordered: tuple[str, ...] = ()  # pairs whose second view was counted from the other end

    @property
    def baseline_std_mm(self) -> float | None:
        """Standard deviation of the baseline length (mm), from the pose covariance."""
        if self.pose_covariance is None:
            return None
        u = self.t / np.linalg.norm(self.t)
        return float(np.sqrt(u @ self.pose_covariance[3:6, 3:6] @ u))


def _rectified_rows(
    views1: Sequence[View],
    views2: Sequence[View],
    cal1: MonoCalibration,
    cal2: MonoCalibration,
    R1: np.ndarray,
    R2: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
) -> np.ndarray:
    """The difference across the epipolar lines of every calibration point after
    rectification, px: y_left - y_right, or x for a pair one above the other (OpenCV then
    aligns columns: its baseline lies along the rectified y, P2[1, 3] the larger)."""
    across = 0 if abs(P2[1, 3]) > abs(P2[0, 3]) else 1
    dy = []
    for v1, v2 in zip(views1, views2, strict=True):
        r1 = rectify_points(v1.image_points, cal1.intrinsics, R1, P1)
        r2 = rectify_points(v2.image_points, cal2.intrinsics, R2, P2)
        dy.append(r1[:, across] - r2[:, across])
    return np.concatenate(dy)


def common_points(a: View, b: View) -> tuple[View, View]:
    """The two views restricted to the target points both cameras saw and kept (all of
    them, for whole views)."""
    if a.ids is None and b.ids is None:
        return a, b
    ids_a = a.ids if a.ids is not None else np.arange(len(a.image_points))
    ids_b = b.ids if b.ids is not None else np.arange(len(b.image_points))
    shared, ia, ib = np.intersect1d(ids_a, ids_b, return_indices=True)
    return (
        View(a.name, a.image_points[ia], a.object_points[ia], shared),
        View(b.name, b.image_points[ib], b.object_points[ib], shared),
    )


def _the_same_points(pairs: list[tuple[View, View]]) -> list[tuple[View, View]]:
    """The pairs restricted to the target points every pair has: OpenCV's fisheye stereo
    calibration takes the same number of points in every view."""
    if len({len(a.image_points) for a, _ in pairs}) <= 1:
        return pairs
    every = reduce(
        np.intersect1d,
        [a.ids if a.ids is not None else np.arange(len(a.image_points)) for a, _ in pairs],
    )
    if len(every) < MIN_PAIR_POINTS:
        raise DegenerateFit(
            f"the pairs share {len(every)} target points (at least {MIN_PAIR_POINTS}): OpenCV's "
            "fisheye stereo calibration needs the same points in every pair; take views of "
            "the whole target"
        )
    whole = View("", np.zeros((len(every), 2)), np.zeros((len(every), 3)), every)
    return [(common_points(a, whole)[0], common_points(b, whole)[0]) for a, b in pairs]


def epipolar_errors(
    views1: Sequence[View],
    views2: Sequence[View],
    i1: CameraIntrinsics,
    i2: CameraIntrinsics,
    R: np.ndarray,
    t: np.ndarray,
) -> np.ndarray:
    """Per pair: RMS distance (px in the second camera) of its points to the epipolar lines
    of the first camera's points, from the essential matrix on ideal normalised points."""
    E = Pose(R, t).essential()
    f2 = i2.camera_matrix[0, 0]
    out = []
    for v1, v2 in zip(views1, views2, strict=True):
        x1 = np.column_stack([undistort_points(v1.image_points, i1), np.ones(len(v1.image_points))])
        x2 = np.column_stack([undistort_points(v2.image_points, i2), np.ones(len(v2.image_points))])
        lines = x1 @ E.T
        d = np.abs((lines * x2).sum(axis=1)) / np.hypot(lines[:, 0], lines[:, 1])
        out.append(float(np.sqrt(np.mean(d**2))) * f2)
    return np.array(out)


def _solve_pair(
    v1: Sequence[View], v2: Sequence[View], i1: CameraIntrinsics, i2: CameraIntrinsics
) -> tuple[float, np.ndarray, np.ndarray]:
    obj = [v.object_points.astype(np.float32).reshape(-1, 1, 3) for v in v1]
    p1 = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in v1]
    p2 = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in v2]
    size = (i1.width, i1.height)
    fisheye = i1.model == "fisheye"
    solve = cv2.fisheye.stereoCalibrate if fisheye else cv2.stereoCalibrate
    flags = cv2.fisheye.CALIB_FIX_INTRINSIC if fisheye else cv2.CALIB_FIX_INTRINSIC
    out = solve(
        obj,
        p1,
        p2,
        i1.camera_matrix,
        i1.dist_coeffs,
        i2.camera_matrix,
        i2.dist_coeffs,
        size,
        flags=flags,
        criteria=CRITERIA,
    )
    return float(out[0]), out[5], out[6].ravel()


def rectify(
    i1: CameraIntrinsics, i2: CameraIntrinsics, R: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, ...]:
    """(R1, R2, P1, P2, Q) of OpenCV's stereoRectify for the pair x2 = R x1 + t."""
    size = (i1.width, i1.height)
    if i1.model == "fisheye":
        return cv2.fisheye.stereoRectify(
            i1.camera_matrix,
            i1.dist_coeffs,
            i2.camera_matrix,
            i2.dist_coeffs,
            size,
            R,
            t.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
        )[:5]
    return cv2.stereoRectify(
        i1.camera_matrix,
        i1.dist_coeffs,
        i2.camera_matrix,
        i2.dist_coeffs,
        size,
        R,
        t.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )[:5]


def calibrate_stereo(
    pairs: Sequence[tuple[View, View]],
    cal1: MonoCalibration,
    cal2: MonoCalibration,
    board: np.ndarray | None = None,
) -> StereoCalibration:
    """Extrinsics between two calibrated cameras from views of the target seen by both
    (each pair restricted to the points both views kept, MIN_PAIR_POINTS or more).

    Intrinsics stay fixed (each camera's own calibration is better conditioned). Pairs are
    first checked against the relative pose most agree on, and a centrosymmetric board's
    pairs (``board``: all its points) counted alike (board_order.order_pairs). Pairs
    whose epipolar error is far above the others' (a mixed-up image order, a moved target)
    are rejected with the reason and the pair solved again.
    """
    ordered = order_pairs(pairs, cal1, cal2, board)
    shared = [common_points(a, b) for a, b in ordered.pairs]
    kept = [p for p in shared if len(p[0].image_points) >= MIN_PAIR_POINTS]
    rejected: list[RejectedView] = list(ordered.rejected)
    i1, i2 = cal1.intrinsics, cal2.intrinsics
    if i1.model == "fisheye":
        kept = _the_same_points(kept)
    while True:
        if len(kept) < 3:
            raise DegenerateFit(f"only {len(kept)} usable view pairs (at least 3 needed)")
        v1 = [a for a, _ in kept]
        v2 = [b for _, b in kept]
        if i1.model != i2.model:
            raise InvalidInput("both cameras of a pair need the same lens model")
        rms, R, t = _solve_pair(v1, v2, i1, i2)
        errors = epipolar_errors(v1, v2, i1, i2, R, t)
        worst = int(np.argmax(errors))
        limit = max(PAIR_OUTLIER_FACTOR * float(np.median(errors)), PAIR_OUTLIER_FLOOR_PX)
        if errors[worst] <= limit or len(kept) <= 3:
            break
        rejected.append(
            RejectedView(
                f"{v1[worst].name}+{v2[worst].name}",
                "pair_mismatch",
                f"epipolar error {errors[worst]:.2f} px against a median of "
                f"{np.median(errors):.2f} px: the two images do not show the same target pose "
                "(check the pairing of file names or order)",
            )
        )
        del kept[worst]
    R1, R2, P1, P2, Q = rectify(i1, i2, R, t)
    dy = _rectified_rows(v1, v2, cal1, cal2, R1, R2, P1, P2)
    return StereoCalibration(
        R,
        t,
        rms,
        float(np.linalg.norm(t)),
        R1,
        R2,
        P1,
        P2,
        Q,
        float(np.sqrt(np.mean(dy**2))),
        {f"{a.name}+{b.name}": float(e) for (a, b), e in zip(kept, errors, strict=True)},
        tuple(rejected),
        None
        if i1.model == "fisheye"
        else stereo_pose_covariance(
            i1,
            i2,
            [v.object_points for v in v1],
            ([v.image_points for v in v1], [v.image_points for v in v2]),
            R,
            t,
        ),
        ordered.reordered,
    )


def loop_closure(
    R12: np.ndarray,
    t12: np.ndarray,
    R23: np.ndarray,
    t23: np.ndarray,
    R13: np.ndarray,
    t13: np.ndarray,
) -> tuple[float, float]:
    """Consistency of three pairwise calibrations (x_b = R_ab x_a + t_ab): the chained
    c1 -> c2 -> c3 transform against the direct c1 -> c3 one, as (rotation deg, translation
    mm) of their difference (paper 003's H3^1 ~ H2^1 H3^2 check)."""
    R_chain = R23 @ R12
    t_chain = R23 @ t12 + t23
    return rotation_angle_deg(R_chain @ R13.T), float(np.linalg.norm(t_chain - t13))
