"""Has a calibration drifted? A few views of the board taken now, checked against it.

A full calibration takes tens of views; a check takes three or four. Per camera, each view's
board pose is solved with the calibration held (PnP) and the reprojection RMS compared with
the calibration's own. PnP hides most of a changed focal length in the board's distance, so
the focal lengths and principal point are then fitted again to the new views (distortion
held: a few views cannot pin it down), and the refit's projection difference against the
calibration (measurement.calibration.compare: the best-fitting rotation taken out) is the
camera's drift in pixels, with its sigma from the refit's own uncertainty. Per camera pair,
the shots both cameras saw give the calibrated geometry's epipolar error (px: a camera
turned on its mount) and, as a scale bar would, the board triangulated with the
calibration against its printed size: a scale error e is a disparity error of e * f * B / Z
px at the board's depth (both cameras refocused alike, a baseline that changed), which
the epipolar lines cannot show.

The alarm limit is stated in pixels: a drift is *drifting* above it (and above three of its
sigmas, so that noise alone does not raise it), *watch* above half of it, *stable* where it
is below the limit by three sigmas, else *inconclusive*: a few views pin a focal length to
a few tenths of a percent, which moves the image's corners by a pixel, so a single camera's
refit is often inconclusive. A camera of a pair whose check is conclusive is judged by the
pair; a calibrated camera without views leaves the check inconclusive.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from measurement.calibration.board_order import counted_from_the_other_end
from measurement.calibration.compare import projection_difference
from measurement.calibration.covariance import intrinsics_covariance
from measurement.calibration.drift_limits import ALARM_PX, DRIFT_VERDICTS, DriftVerdict
from measurement.calibration.mono import CRITERIA, View
from measurement.calibration.stereo import MIN_PAIR_POINTS, common_points, epipolar_errors
from measurement.camera import Calibration, CameraIntrinsics, undistort_points
from measurement.errors import InvalidInput
from measurement.pose import Pose, rotation_angle_deg

MIN_VIEWS_REFIT = 3  # fewer views cannot separate focal length from distance and tilt
SIGNIFICANT = 3.0  # a shift below this many of its sigmas is noise, whatever its size
REFIT_PARAMS = ("fx", "fy", "cx", "cy")
# the views no longer fit the lens model at all (refocused, a different lens)
MISFIT_FACTOR, MISFIT_FLOOR_PX = 3.0, 0.5
MIN_SHOTS_FOR_SIGMA = 3  # fewer: the spread over shots says too little about the size's sigma
# A pair stands in for its cameras' refits where its board size responds to a common
# refocus that moves the pixels by the alarm limit with at least this share of the limit:
# the size test then measures the disparity error a refocus causes, which is what stereo
# measurements suffer. Cameras toed in by 6 degrees respond with 0.21-0.25 px, parallel
# ones with boards flat on 0.001-0.04 px (tests/test_calibration_drift.py's rigs).
FOCUS_RESPONSE_SHARE = 0.2
_HOLD_DISTORTION = (
    cv2.CALIB_USE_INTRINSIC_GUESS
    | cv2.CALIB_FIX_K1
    | cv2.CALIB_FIX_K2
    | cv2.CALIB_FIX_K3
    | cv2.CALIB_FIX_K4
    | cv2.CALIB_FIX_K5
    | cv2.CALIB_FIX_K6
    | cv2.CALIB_FIX_TANGENT_DIST
)


@dataclass(frozen=True)
class CameraDrift:
    """views: how many were used; rms_px: their reprojection RMS with the calibration held,
    calibration_rms_px the calibration's own; shift_px: RMS over the image of how far the
    refit moves each pixel against the calibration, with its sigma and its largest value
    (None with fewer than MIN_VIEWS_REFIT views); refit: the refitted fx, fy, cx, cy."""

    views: int
    rms_px: float
    calibration_rms_px: float | None
    shift_px: float | None = None
    shift_sigma_px: float | None = None
    shift_max_px: float | None = None
    refit: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PairDrift:
    """shots seen by both cameras; epipolar_rms_px: their points' RMS distance to the
    calibrated epipolar lines, epipolar_excess_px what of it the views' own noise does not
    explain (with its sigma); scale_error: the board triangulated with the calibration
    against its printed size (median over shots, 0.001 = 0.1 % too large), scale_px: that
    as a disparity error at the board's depth, with its sigma (spread over shots; None for
    fewer than MIN_SHOTS_FOR_SIGMA); focus_response_px: how far scale_px moves when both
    focal lengths change by as much as moves a camera's pixels by the alarm limit (a pair
    whose board size cannot show a common refocus, e.g. parallel cameras and flat-on
    boards, does not stand in for its cameras' refits); rotation_deg, translation_mm: the
    pair's relative pose from the two cameras' board poses against the calibrated one
    (median over shots, for information)."""

    shots: int
    epipolar_rms_px: float
    epipolar_excess_px: float
    epipolar_sigma_px: float
    scale_error: float
    scale_px: float
    scale_sigma_px: float | None
    focus_response_px: float
    rotation_deg: float
    translation_mm: float


@dataclass(frozen=True)
class DriftCheck:
    """drift_px: the largest drift among the measurements that decided the verdict."""

    cameras: dict[str, CameraDrift]
    pairs: dict[tuple[str, str], PairDrift]
    alarm_px: float
    verdict: DriftVerdict
    rule: str
    drift_px: float


def _pose(view: View, camera: CameraIntrinsics) -> tuple[Pose, np.ndarray]:
    """The board's pose in the camera by PnP with the calibration held, and the residuals."""
    obj = np.asarray(view.object_points, dtype=np.float64)
    img = np.asarray(view.image_points, dtype=np.float64)
    if camera.model == "fisheye":
        img_ideal = cv2.fisheye.undistortPoints(
            img.reshape(-1, 1, 2), camera.camera_matrix, camera.dist_coeffs
        ).reshape(-1, 2)
        ok, rvec, tvec = cv2.solvePnP(obj, img_ideal, np.eye(3), None)
        proj = cv2.fisheye.projectPoints(
            obj.reshape(-1, 1, 3), rvec, tvec, camera.camera_matrix, camera.dist_coeffs
        )[0]
    else:
        ok, rvec, tvec = cv2.solvePnP(obj, img, camera.camera_matrix, camera.dist_coeffs)
        rvec, tvec = cv2.solvePnPRefineLM(
            obj, img, camera.camera_matrix, camera.dist_coeffs, rvec, tvec
        )
        proj = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix, camera.dist_coeffs)[0]
    if not ok:
        raise InvalidInput(f"{view.name}: the board's pose could not be solved")
    return Pose(cv2.Rodrigues(rvec)[0], tvec.ravel()), img - proj.reshape(-1, 2)


def _refit(
    views: Sequence[View], camera: CameraIntrinsics
) -> tuple[CameraIntrinsics, np.ndarray | None]:
    """fx, fy, cx, cy fitted again to the views, distortion held; and their covariance (None
    for a fisheye lens)."""
    obj = [np.asarray(v.object_points, dtype=np.float32).reshape(-1, 1, 3) for v in views]
    img = [np.asarray(v.image_points, dtype=np.float32).reshape(-1, 1, 2) for v in views]
    size = (camera.width, camera.height)
    K0, d0 = camera.camera_matrix.copy(), camera.dist_coeffs.copy()
    if camera.model == "fisheye":
        flags = (
            cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
            | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
            | cv2.fisheye.CALIB_FIX_SKEW
            | cv2.fisheye.CALIB_FIX_K1
            | cv2.fisheye.CALIB_FIX_K2
            | cv2.fisheye.CALIB_FIX_K3
            | cv2.fisheye.CALIB_FIX_K4
        )
        _, K, _, _, _ = cv2.fisheye.calibrate(
            obj, img, size, K0, d0.reshape(-1, 1), flags=flags, criteria=CRITERIA
        )
        return camera.with_parameters(REFIT_PARAMS, K[[0, 1, 0, 1], [0, 1, 2, 2]]), None
    flags = _HOLD_DISTORTION | (cv2.CALIB_RATIONAL_MODEL if d0.size >= 8 else 0)
    _, K, _, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, size, K0, d0, flags=flags, criteria=CRITERIA
    )
    refit = camera.with_parameters(REFIT_PARAMS, K[[0, 1, 0, 1], [0, 1, 2, 2]])
    Rs = [cv2.Rodrigues(r)[0] for r in rvecs]
    ts = [np.asarray(t, dtype=np.float64).ravel() for t in tvecs]
    residuals = [
        v.image_points
        - cv2.projectPoints(v.object_points, r, t, refit.camera_matrix, refit.dist_coeffs)[
            0
        ].reshape(-1, 2)
        for v, r, t in zip(views, rvecs, tvecs, strict=True)
    ]
    cov = intrinsics_covariance(
        refit, REFIT_PARAMS, [v.object_points for v in views], Rs, ts, residuals
    )
    return refit, cov


def _shift_sigma(camera: CameraIntrinsics, cov: np.ndarray) -> float:
    """The sigma of the RMS projection shift that the refit's own uncertainty explains: each
    pixel's displacement linearised in fx, fy, cx, cy (numerically), propagated with the
    refit's covariance, averaged over the image."""
    base = camera.parameters(REFIT_PARAMS)
    steps = np.sqrt(np.diag(cov))
    D = np.stack(
        [
            projection_difference(
                camera, camera.with_parameters(REFIT_PARAMS, base + np.eye(4)[i] * steps[i])
            ).difference.reshape(-1, 2)
            / steps[i]
            for i in range(4)
        ],
        axis=-1,
    )  # (pixels, 2, 4)
    var = np.einsum("pai,ij,paj->p", D, cov, D)
    return float(np.sqrt(var.mean()))


def _camera_drift(
    views: Sequence[View], camera: CameraIntrinsics, calibration_rms: float | None
) -> CameraDrift:
    r = np.concatenate([_pose(v, camera)[1] for v in views])
    rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    if len(views) < MIN_VIEWS_REFIT:
        return CameraDrift(len(views), rms, calibration_rms)
    refit, cov = _refit(views, camera)
    diff = projection_difference(camera, refit)
    sigma = None if cov is None else _shift_sigma(camera, cov)
    fitted = dict(
        zip(REFIT_PARAMS, (float(v) for v in refit.parameters(REFIT_PARAMS)), strict=True)
    )
    return CameraDrift(len(views), rms, calibration_rms, diff.rms_px, sigma, diff.max_px, fitted)


def _level(value: float, sigma: float | None, alarm: float) -> DriftVerdict:
    """drifting / watch above the alarm / half of it (and above three sigmas); stable below
    the alarm by three sigmas; else inconclusive (also without a sigma)."""
    if sigma is None or not np.isfinite(sigma) or not np.isfinite(value):
        return "inconclusive"
    noise = SIGNIFICANT * sigma
    if value > alarm and value > noise:
        return "drifting"
    if value > alarm / 2 and value > noise:
        return "watch"
    return "stable" if value + noise <= alarm else "inconclusive"


def _scale_error(
    v1: View, v2: View, i1: CameraIntrinsics, i2: CameraIntrinsics, pose: Pose
) -> tuple[float, float]:
    """The board's points triangulated with the calibration: (its size against the printed
    one less 1, the disparity in px that a unit scale error makes at its depth, f B / Z)."""
    x1, x2 = undistort_points(v1.image_points, i1), undistort_points(v2.image_points, i2)
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([pose.R, pose.t.reshape(3, 1)])
    X = cv2.triangulatePoints(P1, P2, x1.T, x2.T)
    X = (X[:3] / X[3]).T
    obj = v1.object_points
    s = np.sqrt(
        np.mean(np.sum((X - X.mean(0)) ** 2, 1)) / np.mean(np.sum((obj - obj.mean(0)) ** 2, 1))
    )
    depth = float(np.median(X[:, 2]))
    f = (i1.camera_matrix[0, 0] + i2.camera_matrix[0, 0]) / 2
    return float(s - 1.0), float(f * np.linalg.norm(pose.t) / depth)


def _refocused(camera: CameraIntrinsics, delta: float) -> CameraIntrinsics:
    f = camera.parameters(("fx", "fy")) * (1 + delta)
    return camera.with_parameters(("fx", "fy"), f)


def _pair_drift(
    first: dict[str, View],
    second: dict[str, View],
    i1: CameraIntrinsics,
    i2: CameraIntrinsics,
    pose: Pose,
    board: np.ndarray | None,
    noise_px: float,
    refocus: float,
) -> PairDrift | None:
    """The pair's check over the shots both cameras saw (each shot restricted to the points
    both views have; a centrosymmetric board's second view counted the way that fits).
    noise_px: the epipolar RMS the views' own noise gives; refocus: the relative change of
    both focal lengths whose effect on the board's size is reported as focus_response_px."""
    pairs = []
    for key in sorted(set(first) & set(second)):
        a, b = common_points(first[key], second[key])
        if board is not None:
            ta, tb = common_points(first[key], counted_from_the_other_end(second[key], board))
            as_counted = epipolar_errors([a], [b], i1, i2, pose.R, pose.t)[0]
            if len(ta.image_points) >= MIN_PAIR_POINTS and (
                epipolar_errors([ta], [tb], i1, i2, pose.R, pose.t)[0] < as_counted
            ):
                a, b = ta, tb
        if len(a.image_points) >= MIN_PAIR_POINTS:
            pairs.append((a, b))
    if not pairs:
        return None
    errors = epipolar_errors([a for a, _ in pairs], [b for _, b in pairs], i1, i2, pose.R, pose.t)
    epi = float(np.sqrt(np.mean(errors**2)))
    n_points = sum(len(a.image_points) for a, _ in pairs)

    def size(c1: CameraIntrinsics, c2: CameraIntrinsics) -> tuple[float, float, list[float]]:
        scale = [_scale_error(a, b, c1, c2, pose) for a, b in pairs]
        e = float(np.median([s for s, _ in scale]))
        return e, float(np.median([d for _, d in scale])), [s * d for s, d in scale]

    e, per_px, shots = size(i1, i2)
    moved, _, _ = size(_refocused(i1, refocus), _refocused(i2, refocus))
    spread = (
        float(np.std(shots, ddof=1) / np.sqrt(len(shots)))
        if len(shots) >= MIN_SHOTS_FOR_SIGMA
        else None
    )
    rel = []
    for a, b in pairs:
        pa, _ = _pose(a, i1)
        pb, _ = _pose(b, i2)
        rel.append(pb.compose(pa.inverse()))
    return PairDrift(
        len(pairs),
        epi,
        float(np.sqrt(max(epi**2 - noise_px**2, 0.0))),
        noise_px / np.sqrt(n_points),
        e,
        abs(e) * per_px,
        spread,
        abs(moved - e) * per_px,
        float(np.median([rotation_angle_deg(p.R @ pose.R.T) for p in rel])),
        float(np.median([np.linalg.norm(p.t - pose.t) for p in rel])),
    )


def check_drift(
    views: Mapping[str, Mapping[str, View]],
    calibration: Calibration,
    calibration_rms: Mapping[str, float] | None = None,
    alarm_px: float = ALARM_PX,
    board: np.ndarray | None = None,
) -> DriftCheck:
    """views: by camera role, by shot key (a shot's images of several cameras taken
    together), the board as detected; calibration: the one to check; calibration_rms: each
    camera's RMS when it was calibrated; board: all the target's points where it is
    centrosymmetric."""
    if not np.isfinite(alarm_px) or alarm_px <= 0:
        raise InvalidInput(f"the alarm limit must be a positive number of pixels, not {alarm_px}")
    rms_of = calibration_rms or {}
    cameras: dict[str, CameraDrift] = {}
    for role, by_key in views.items():
        if role not in calibration.cameras:
            raise InvalidInput(f"the calibration has no camera '{role}'")
        if by_key:
            cameras[role] = _camera_drift(
                [by_key[k] for k in sorted(by_key)], calibration.cameras[role], rms_of.get(role)
            )
    if not cameras:
        raise InvalidInput("no view of the board to check the calibration with")
    pairs: dict[tuple[str, str], PairDrift] = {}
    for role, cam_pose in calibration.poses.items():
        ref = cam_pose.reference
        if ref not in cameras or role not in cameras:
            continue
        i1 = calibration.cameras[ref]
        # the epipolar RMS the views' noise alone gives: each camera's 2-D RMS over root 2
        # per axis, both cameras' across the line
        noise = float(np.sqrt((cameras[ref].rms_px ** 2 + cameras[role].rms_px ** 2) / 2))
        # the relative focal change that moves the reference camera's pixels by the alarm
        # limit (RMS over its image)
        refocus = alarm_px / float(np.hypot(i1.width, i1.height) / np.sqrt(12))
        found = _pair_drift(
            dict(views[ref]),
            dict(views[role]),
            i1,
            calibration.cameras[role],
            Pose(cam_pose.R_cam_ref, cam_pose.t_cam_ref),
            board,
            noise,
            refocus,
        )
        if found is not None:
            pairs[(ref, role)] = found
    unseen = [r for r in calibration.cameras if r not in cameras]
    return _graded(cameras, pairs, alarm_px, unseen)


def _graded(
    cameras: dict[str, CameraDrift],
    pairs: dict[tuple[str, str], PairDrift],
    alarm: float,
    unseen: list[str],
) -> DriftCheck:
    verdict: DriftVerdict = "stable"
    rules, counted = [], []

    def worse(level: DriftVerdict) -> None:
        nonlocal verdict
        verdict = max(verdict, level, key=DRIFT_VERDICTS.index)

    judged = set()  # cameras of a pair whose check is conclusive and sees a refocus
    for (a, b), p in pairs.items():
        epi = _level(p.epipolar_excess_px, p.epipolar_sigma_px, alarm)
        scale = _level(p.scale_px, p.scale_sigma_px, alarm)
        worse(epi)
        worse(scale)
        counted += [
            v
            for v, lv in ((p.epipolar_excess_px, epi), (p.scale_px, scale))
            if lv != "inconclusive"
        ]
        sigma = "" if p.scale_sigma_px is None else f" ± {p.scale_sigma_px:.3f}"
        few = (
            f", {p.shots} shots: take {MIN_SHOTS_FOR_SIGMA} or more"
            if p.scale_sigma_px is None
            else ""
        )
        rules.append(
            f"{a}-{b}: epipolar error {p.epipolar_rms_px:.3f} px, {p.epipolar_excess_px:.3f} px "
            f"beyond the views' noise ({epi}); board size {100 * p.scale_error:+.3f} %, "
            f"{p.scale_px:.3f}{sigma} px of disparity ({scale}{few})"
        )
        sees_focus = p.focus_response_px >= FOCUS_RESPONSE_SHARE * alarm
        if "inconclusive" not in (epi, scale) and sees_focus:
            judged |= {a, b}
        elif not sees_focus:
            rules.append(
                f"{a}-{b}: the board's size hardly shows a common refocus here "
                f"({p.focus_response_px:.2f} px for one that moves the pixels by the limit): "
                "each camera's own refit counts"
            )
    for role, c in cameras.items():
        if c.calibration_rms_px is not None and c.rms_px > max(
            MISFIT_FACTOR * c.calibration_rms_px, MISFIT_FLOOR_PX
        ):
            worse("drifting")
            counted.append(c.rms_px)
            rules.append(
                f"{role}: the views reproject to {c.rms_px:.3f} px against "
                f"{c.calibration_rms_px:.3f} px when calibrated (drifting: refocused or "
                "another lens?)"
            )
        if c.shift_px is None:
            level: DriftVerdict = "inconclusive"
            rules.append(f"{role}: {c.views} views, too few to refit (at least {MIN_VIEWS_REFIT})")
        else:
            level = _level(c.shift_px, c.shift_sigma_px, alarm)
            sigma = "" if c.shift_sigma_px is None else f" ± {c.shift_sigma_px:.3f}"
            rules.append(f"{role}: pixels moved {c.shift_px:.3f}{sigma} px RMS ({level})")
        if level == "inconclusive" and role in judged:
            rules.append(f"{role}: its pair's check decides")
            continue
        if level == "inconclusive" and c.shift_px is not None:
            resolve = SIGNIFICANT * (c.shift_sigma_px or np.inf)
            rules.append(
                f"{role}: these views resolve {resolve:.2f} px, not the {alarm:g} px limit: add "
                "views tilted by 45 degrees or more that reach the image's corners, or "
                "recalibrate and compare"
            )
        if c.shift_px is not None and level != "inconclusive":
            counted.append(c.shift_px)
        worse(level)
    for role in unseen:
        worse("inconclusive")
        rules.append(f"{role}: no view of the board, not checked")
    rule = f"alarm limit {alarm:g} px; " + "; ".join(rules)
    return DriftCheck(cameras, pairs, alarm, verdict, rule, max(counted, default=0.0))
