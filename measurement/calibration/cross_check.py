"""Leave-one-view-out: does the calibration's spread over its own views agree with the
uncertainty it states?

The formal covariance (the inverse normal matrix scaled by the residual variance) assumes
independent corner errors and a model that fits; real corners err together along a view's
edges, and a lens the model cannot follow leaves errors that differ from view to view. Both
show as parameters that move more, when one view is left out, than the formal covariance
says. The jackknife over views measures that spread without either assumption:
cov = (n - 1) / n * sum_i (theta_i - mean)(theta_i - mean)^T over the n solutions that each
leave one view out. A calibration states the larger of the two for each parameter (the
formal covariance scaled, its correlations kept), and a fisheye calibration, which has no
formal covariance here, states the jackknife's.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics

MIN_VIEWS = 5  # fewer: the spread of the leave-one-out solutions says little
# How far the jackknife's sigma strays from a right formal sigma by chance: to about
# 1 / sqrt(2 (n - 1)) per parameter, more with few views of unequal weight (exact corners
# with 0.1 px noise, 20 calibrations, `python -m bench calibration --quick`: 10 views median
# ratio 1.24, 90th percentile 1.69, worst 1.79; 16 views 1.05, 1.23, 1.28). Below
# AGREE_SLACK / sqrt(n - 1) above 1 the two agree (1.83 for 10 views, 1.65 for 16).
AGREE_SLACK = 2.5
CORE = ("fx", "fy", "cx", "cy")
FISHEYE_PARAMS = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
# each leave-one-out solve starts at the full solution: a few iterations reach it
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)


@dataclass(frozen=True, eq=False)
class ViewJackknife:
    """The jackknife covariance (p, p) of the named parameters over ``views`` views, the
    formal standard deviations it was compared with (empty without a formal covariance),
    and ratio: the RMS over fx, fy, cx, cy of jackknife sigma / formal sigma (None without a
    formal covariance)."""

    names: tuple[str, ...]
    covariance: np.ndarray
    views: int
    formal_std: dict[str, float]
    ratio: float | None

    @property
    def disagrees(self) -> bool:
        """The spread over views exceeds the formal sigma by more than chance explains."""
        return self.ratio is not None and self.ratio > 1.0 + AGREE_SLACK / np.sqrt(self.views - 1)

    @property
    def std(self) -> dict[str, float]:
        return {
            n: float(np.sqrt(v)) for n, v in zip(self.names, np.diag(self.covariance), strict=True)
        }


def _solve(
    object_points: Sequence[np.ndarray],
    image_points: Sequence[np.ndarray],
    camera: CameraIntrinsics,
    flags: int,
) -> CameraIntrinsics:
    """The intrinsics from these views, starting at ``camera`` (same model and flags)."""
    obj = [o.astype(np.float32).reshape(-1, 1, 3) for o in object_points]
    img = [p.astype(np.float32).reshape(-1, 1, 2) for p in image_points]
    size = (camera.width, camera.height)
    K0, d0 = camera.camera_matrix.copy(), camera.dist_coeffs.copy()
    if camera.model == "fisheye":
        fisheye_flags = (
            cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
            | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
            | cv2.fisheye.CALIB_FIX_SKEW
            | flags  # what the calibration held (FitOptions)
        )
        _, K, d, _, _ = cv2.fisheye.calibrate(
            obj, img, size, K0, d0.reshape(-1, 1), flags=fisheye_flags, criteria=CRITERIA
        )
    else:
        _, K, d, _, _ = cv2.calibrateCamera(
            obj, img, size, K0, d0, flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=CRITERIA
        )
    return CameraIntrinsics(K, d.ravel()[: d0.size], camera.width, camera.height, camera.model)


def view_jackknife(
    object_points: Sequence[np.ndarray],
    image_points: Sequence[np.ndarray],
    camera: CameraIntrinsics,
    flags: int,
    formal_std: dict[str, float],
) -> ViewJackknife | None:
    """The jackknife over the calibration's views (object points (N, 3) mm and image points
    (N, 2) px per view, as solved) about ``camera``, its solution; None for fewer than
    MIN_VIEWS views or where a leave-one-out solve fails."""
    n = len(object_points)
    if n < MIN_VIEWS:
        return None
    names = camera.covariance_params or (FISHEYE_PARAMS if camera.model == "fisheye" else CORE)
    solutions = []
    for k in range(n):
        keep = [i for i in range(n) if i != k]
        try:
            sub = _solve(
                [object_points[i] for i in keep], [image_points[i] for i in keep], camera, flags
            )
        except cv2.error:
            return None
        solutions.append(sub.parameters(names))
    theta = np.array(solutions)
    d = theta - theta.mean(axis=0)
    cov = (n - 1) / n * d.T @ d
    jack = {name: float(np.sqrt(cov[i, i])) for i, name in enumerate(names)}
    ratios = [jack[c] / formal_std[c] for c in CORE if formal_std.get(c, 0.0) > 0]
    ratio = float(np.sqrt(np.mean(np.square(ratios)))) if ratios else None
    return ViewJackknife(tuple(names), cov, n, dict(formal_std), ratio)
