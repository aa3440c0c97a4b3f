"""Single-camera calibration with automatic rejection of outlier views.

Distortion models: ``pinhole`` (k1, k2, p1, p2), ``pinhole_k3`` (+ k3), ``rational``
(k1..k6, p1, p2) and ``fisheye`` (Kannala-Brandt k1..k4).
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np
from scipy import stats

from measurement.calibration.covariance import (
    free_parameters,
    intrinsics_covariance,
    with_tied_fy,
)
from measurement.calibration.cross_check import ViewJackknife, view_jackknife
from measurement.camera import CameraIntrinsics, project_points
from measurement.errors import DegenerateFit, InvalidInput

DistortionModel = Literal["pinhole", "pinhole_k3", "rational", "fisheye"]
# Below this many views no view is rejected as an outlier: among so few, the odd one out
# may be the one that shows what the others cannot.
REJECT_FROM_VIEWS = 5
OUTLIER_FACTOR = 3.0  # a view whose RMS exceeds this many times the median is rejected
OUTLIER_FLOOR_PX = 0.3  # ...unless it is below this (all views fine)
# A corner whose residual departs from its neighbours' by more than this many times the
# robust RMS of such departures (and the floor) is left out alone (a corner the detector
# misplaced), rather than losing its whole view;
# a view that would keep fewer than CORNERS_KEPT of its corners is judged as a view.
CORNER_FACTOR, CORNER_FLOOR_PX, CORNERS_KEPT = 5.0, 0.5, 0.5
CORNER_ROUNDS = 20  # each round leaves out the worst corner, then solves again
MIN_CORNERS = 6  # a view keeps at least this many (PnP and the flexible model need them)
NEIGHBOURS = 6  # a corner is judged against this many nearest corners of its view
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
# names of OpenCV's stdDeviationsIntrinsics entries
STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


ZEROABLE = ("k1", "k2", "k3", "k4", "k5", "k6", "tangential")
_ZERO_FLAGS = {
    "k1": cv2.CALIB_FIX_K1,
    "k2": cv2.CALIB_FIX_K2,
    "k3": cv2.CALIB_FIX_K3,
    "k4": cv2.CALIB_FIX_K4,
    "k5": cv2.CALIB_FIX_K5,
    "k6": cv2.CALIB_FIX_K6,
    "tangential": cv2.CALIB_ZERO_TANGENT_DIST,
}
_FISHEYE_ZERO_FLAGS = {
    "k1": cv2.fisheye.CALIB_FIX_K1,
    "k2": cv2.fisheye.CALIB_FIX_K2,
    "k3": cv2.fisheye.CALIB_FIX_K3,
    "k4": cv2.fisheye.CALIB_FIX_K4,
}
# the distortion terms each model has (fisheye: Kannala-Brandt's), named as ZEROABLE does
MODEL_TERMS: dict[str, tuple[str, ...]] = {
    "pinhole": ("k1", "k2", "tangential"),
    "pinhole_k3": ("k1", "k2", "k3", "tangential"),
    "rational": ("k1", "k2", "k3", "k4", "k5", "k6", "tangential"),
    "fisheye": ("k1", "k2", "k3", "k4"),
}


@dataclass(frozen=True)
class FitOptions:
    """What an engineer holds instead of estimating: the principal point at the image
    centre, the aspect ratio at square pixels (fy = fx), named distortion terms at zero
    (from ZEROABLE; "tangential" is p1 and p2 together, as OpenCV holds them)."""

    fix_principal_point: bool = False
    fix_aspect_ratio: bool = False
    zero: tuple[str, ...] = ()

    def checked(self, model: DistortionModel) -> "FitOptions":
        """These options, refused where the model has no such term or cannot hold it."""
        unknown = [t for t in self.zero if t not in MODEL_TERMS[model]]
        if unknown:
            raise InvalidInput(
                f"the {model} model has no term {', '.join(unknown)} to hold at zero "
                f"(it has {', '.join(MODEL_TERMS[model])})"
            )
        if model == "fisheye" and self.fix_aspect_ratio:
            raise InvalidInput("OpenCV's fisheye calibration cannot hold the aspect ratio")
        return self

    @property
    def min_views(self) -> int:
        """The fewest views a solve can take at all: each view's homography gives two
        constraints on the focal lengths and principal point (Zhang). That many views solve;
        they do not determine the camera well (two fully free views may miss fx badly), and
        the quality report rates fewer than six poor."""
        core = 2 if self.fix_principal_point else 4
        core -= 1 if self.fix_aspect_ratio else 0
        return max(1, -(-core // 2))

    def flags(self, model: DistortionModel) -> int:
        if model == "fisheye":
            flags = cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT if self.fix_principal_point else 0
            for t in self.zero:
                flags |= _FISHEYE_ZERO_FLAGS[t]
            return flags
        flags = cv2.CALIB_FIX_PRINCIPAL_POINT if self.fix_principal_point else 0
        flags |= cv2.CALIB_FIX_ASPECT_RATIO if self.fix_aspect_ratio else 0
        for t in self.zero:
            flags |= _ZERO_FLAGS[t]
        return flags

    def estimated(self, names: Sequence[str]) -> tuple[str, ...]:
        """Of a model's parameter names, those still estimated (fy goes with fx)."""
        held = {"k1", "k2", "k3", "k4", "k5", "k6"} & set(self.zero)
        if "tangential" in self.zero:
            held |= {"p1", "p2"}
        if self.fix_principal_point:
            held |= {"cx", "cy"}
        if self.fix_aspect_ratio:
            held.add("fy")
        return tuple(n for n in names if n not in held)


ESTIMATE_ALL = FitOptions()  # nothing held


@dataclass(frozen=True, eq=False)
class View:
    """One usable observation: image points (N, 2) px of object points (N, 3) mm; ids (N,):
    which target points they are, where a view may show part of the target (ChArUco)."""

    name: str
    image_points: np.ndarray
    object_points: np.ndarray
    ids: np.ndarray | None = None


@dataclass(frozen=True)
class RejectedView:
    name: str
    reason: str  # not_found | partial | blurred | residual_outlier | pair_mismatch
    detail: str


@dataclass(frozen=True, eq=False)
class MonoCalibration:
    """intrinsics; per kept view: rms (px), residuals (N, 2) px (detected - reprojected),
    pose R_cam_board (3, 3) and t_cam_board (3,) mm; std: standard deviations of the
    intrinsic parameters by name; rms over all kept points. Where the leave-one-view-out
    spread exceeds the formal uncertainty, std and the covariance are the larger (jackknife);
    a fisheye calibration's are the jackknife's."""

    intrinsics: CameraIntrinsics
    rms: float
    views: tuple[str, ...]
    view_rms: tuple[float, ...]
    residuals: tuple[np.ndarray, ...]
    R_cam_board: tuple[np.ndarray, ...]
    t_cam_board: tuple[np.ndarray, ...]
    points: tuple[np.ndarray, ...] = ()  # image points as solved (circle grids: corrected)
    # per kept view, the target points solved with and their ids (None: all, in order); a
    # view loses its outlier corners (corner_outliers: by view, the ids left out)
    object_points: tuple[np.ndarray, ...] = ()
    ids: tuple[np.ndarray | None, ...] = ()
    corner_outliers: dict[str, tuple[int, ...]] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    rejected: tuple[RejectedView, ...] = ()
    jackknife: ViewJackknife | None = None  # the leave-one-view-out check (cross_check)
    model_check: "ModelCheck | None" = None  # against the next richer model (cross_check)
    options: FitOptions = ESTIMATE_ALL  # what was held instead of estimated

    def solved_views(self) -> tuple[View, ...]:
        """The kept views as solved: their names, image points (circle grids: corrected),
        target points and ids (outlier corners left out)."""
        return tuple(
            View(n, p, o, i)
            for n, p, o, i in zip(
                self.views, self.points, self.object_points, self.ids, strict=True
            )
        )


def _flags(model: DistortionModel, options: FitOptions = ESTIMATE_ALL) -> int:
    base = {
        "pinhole": cv2.CALIB_FIX_K3,
        "pinhole_k3": 0,
        "rational": cv2.CALIB_RATIONAL_MODEL,
        "fisheye": 0,
    }[model]
    return base | options.flags(model)


def _solve(
    views: Sequence[View],
    size: tuple[int, int],
    model: DistortionModel,
    options: FitOptions = ESTIMATE_ALL,
    covariance: bool = True,
) -> MonoCalibration:
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
    std: dict[str, float] = {}
    if model == "fisheye":
        flags = (
            cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
            | cv2.fisheye.CALIB_FIX_SKEW
            | options.flags(model)
        )
        try:
            # OpenCV's stubs admit no None for the matrices it computes (it takes them)
            _, K, d, rvecs, tvecs = cv2.fisheye.calibrate(  # type: ignore[call-overload]
                [o.reshape(-1, 1, 3) for o in obj],
                img,
                size,
                None,
                None,
                flags=flags,
                criteria=CRITERIA,
            )
        except cv2.error as exc:
            raise DegenerateFit(f"fisheye calibration failed: {exc.err}") from exc
    else:
        _, K, d, rvecs, tvecs, std_in, _, _ = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
            obj, img, size, None, None, flags=_flags(model, options), criteria=CRITERIA
        )
        std = {n: float(s) for n, s in zip(STD_NAMES, std_in.ravel(), strict=False)}
        std = {n: s for n, s in std.items() if s > 0}
    d = d.ravel()
    if model == "pinhole":
        d = d[:5]
    intr = CameraIntrinsics(K, d, size[0], size[1], "fisheye" if model == "fisheye" else "pinhole")
    residuals, view_rms, Rs, ts = [], [], [], []
    for v, rv, tv in zip(views, rvecs, tvecs, strict=True):
        if model == "fisheye":
            proj, _ = cv2.fisheye.projectPoints(v.object_points.reshape(-1, 1, 3), rv, tv, K, d)
        else:
            proj, _ = cv2.projectPoints(v.object_points, rv, tv, K, d)
        r = v.image_points - proj.reshape(-1, 2)
        residuals.append(r)
        view_rms.append(float(np.sqrt((r**2).sum(axis=1).mean())))
        Rs.append(cv2.Rodrigues(rv)[0])
        ts.append(np.asarray(tv, dtype=np.float64).ravel())
    if model != "fisheye" and covariance:
        free = options.estimated(free_parameters(d.size, fix_k3=model == "pinhole"))
        tied = options.fix_aspect_ratio
        cov = intrinsics_covariance(
            intr, free, [v.object_points for v in views], Rs, ts, residuals, tied
        )
        if tied:
            cov, free = with_tied_fy(cov, free, intr)
        intr = replace(intr, covariance=cov, covariance_params=free)
    all_r = np.concatenate(residuals)
    return MonoCalibration(
        intr,
        float(np.sqrt((all_r**2).sum(axis=1).mean())),
        tuple(v.name for v in views),
        tuple(view_rms),
        tuple(residuals),
        tuple(Rs),
        tuple(ts),
        tuple(v.image_points for v in views),
        tuple(v.object_points for v in views),
        tuple(v.ids for v in views),
        std=std,
        options=options,
    )


def _ellipse_offsets(view: View, cal: MonoCalibration, k: int, radius_mm: float) -> np.ndarray:
    """(N, 2) px: where the centre of each dot's image ellipse lies relative to the image of
    the dot's centre, for view k of ``cal`` (perspective and distortion both move it)."""
    theta = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)]) * radius_mm
    pts = (view.object_points[:, None, :] + ring[None]).reshape(-1, 3)
    R, t = cal.R_cam_board[k], cal.t_cam_board[k]
    px = project_points(np.vstack([pts, view.object_points]) @ R.T + t, cal.intrinsics)
    rim = px[: len(pts)].reshape(len(view.object_points), len(theta), 2)
    centres = np.array([cv2.fitEllipseDirect(r.astype(np.float32))[0] for r in rim])
    return centres - px[len(pts) :]


# the model with the next terms, how many more parameters it estimates, and how many in all
RICHER: dict[str, tuple[DistortionModel, int, int]] = {
    "pinhole": ("pinhole_k3", 1, 9),
    "pinhole_k3": ("rational", 3, 12),
}
BETTER_P = 1e-3  # a richer model whose improvement chance explains less often is better...
# ...and that matters: with thousands of corners (whose errors are not quite independent) a
# negligible gain passes the F test alone
MIN_RMS_GAIN = 0.02
DEGENERATE_COEFFICIENT = 10.0  # rational coefficients beyond this cancel each other


@dataclass(frozen=True)
class ModelCheck:
    """The calibration's model against the next richer one on the same views: its RMS, the
    F statistic of the improvement and its p-value (the chance of an improvement at least
    this large were the extra terms zero); degenerate: the largest |coefficient| of a
    rational fit whose numerator and denominator cancel, else None; base_rms_px: the
    calibration's own RMS. The richer model fits better where the F test says so and the
    RMS falls by MIN_RMS_GAIN or more."""

    richer: str
    rms_px: float
    f_statistic: float
    p_value: float
    degenerate: float | None = None

    base_rms_px: float = 0.0

    @property
    def richer_fits_better(self) -> bool:
        gain = 1.0 - self.rms_px / self.base_rms_px if self.base_rms_px > 0 else 0.0
        return self.p_value < BETTER_P and gain >= MIN_RMS_GAIN


def _model_checked(
    cal: MonoCalibration, views: Sequence[View], model: DistortionModel
) -> MonoCalibration:
    """The calibration with its model checked against the next richer one (an F test on the
    residuals of the same views), and a rational fit checked for degenerate coefficients."""
    degenerate = None
    if model == "rational":
        k = np.abs(cal.intrinsics.dist_coeffs[[0, 1, 4, 5, 6, 7]])
        degenerate = float(k.max()) if k.max() > DEGENERATE_COEFFICIENT else None
    if model not in RICHER:
        check = ModelCheck(model, cal.rms, 0.0, 1.0, degenerate, cal.rms) if degenerate else None
        return replace(cal, model_check=check)
    richer, extra, n_intrinsic = RICHER[model]
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [p.astype(np.float32).reshape(-1, 1, 2) for p in cal.points]
    size = (cal.intrinsics.width, cal.intrinsics.height)
    rich_rms, *_ = cv2.calibrateCamera(
        obj, img, size, None, None, flags=_flags(richer, cal.options), criteria=CRITERIA
    )
    n_points = sum(len(v.object_points) for v in views)
    dof = 2 * n_points - n_intrinsic - 6 * len(views)
    rss, rss_rich = cal.rms**2 * n_points, float(rich_rms) ** 2 * n_points
    if dof <= 0 or rss_rich <= 0:
        return cal
    F = max((rss - rss_rich) / extra, 0.0) / (rss_rich / dof)
    p = float(stats.f.sf(F, extra, dof))
    check = ModelCheck(richer, float(rich_rms), float(F), p, degenerate, cal.rms)
    return replace(cal, model_check=check)


def _cross_checked(
    cal: MonoCalibration, views: Sequence[View], model: DistortionModel
) -> MonoCalibration:
    """The calibration stating the larger of its formal and its leave-one-view-out
    uncertainty where the two disagree (the formal covariance scaled, its correlations
    kept), with the check."""
    jack = view_jackknife(
        [v.object_points for v in views],
        list(cal.points),
        cal.intrinsics,
        _flags(model, cal.options),
        cal.std,
    )
    if jack is None:
        return cal
    intr, std = cal.intrinsics, dict(cal.std)
    if intr.covariance is None:  # fisheye: the jackknife is the only estimate
        intr = replace(intr, covariance=jack.covariance, covariance_params=jack.names)
        std = jack.std
    elif jack.disagrees:
        # each parameter's sigma the larger of the two, their correlations kept
        formal = np.sqrt(np.diag(intr.covariance))
        scatter = np.sqrt(np.diag(jack.covariance))
        grow = np.where(formal > 0, np.maximum(scatter / np.where(formal > 0, formal, 1), 1), 1)
        intr = replace(intr, covariance=intr.covariance * np.outer(grow, grow))
        by_name = dict(zip(jack.names, grow, strict=True))
        std = {name: s * float(by_name.get(name, 1.0)) for name, s in std.items()}
    return replace(cal, intrinsics=intr, std=std, jackknife=jack)


def _local_deviation(object_points: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """(N,) px: how far each corner's residual is from the median residual of its nearest
    NEIGHBOURS on the target. A lens the model cannot follow moves neighbours alike (that
    is the model check's to see); a misplaced corner moves alone."""
    d = np.linalg.norm(object_points[:, None, :2] - object_points[None, :, :2], axis=2)
    near = np.argsort(d, axis=1)[:, 1 : NEIGHBOURS + 1]
    local = np.median(residuals[near], axis=1)
    return np.linalg.norm(residuals - local, axis=1)


def _flexible_residuals(
    views: Sequence[View], size: tuple[int, int], model: DistortionModel
) -> list[np.ndarray]:
    """Each view's residuals (N, 2) px under the most flexible model of the lens's family
    (rational for pinhole lenses): what is left is the corners' own error, not a
    distortion the calibration's model cannot follow (which is the model check's)."""
    flexible: DistortionModel = "fisheye" if model == "fisheye" else "rational"
    return list(_solve(views, size, flexible, covariance=False).residuals)


def _without_outlier_corners(
    views: Sequence[View], residuals: Sequence[np.ndarray], detected: Mapping[str, int]
) -> tuple[list[View], dict[str, tuple[int, ...]]]:
    """The views without the worst corner of all where it is an outlier (see CORNER_FACTOR),
    and by view the id of the corner left out: one corner a round, as a misplaced corner
    pulls its view's pose (and the flexible model) and with them other corners' residuals.
    The robust RMS is the median's: for 2-D Gaussian residuals the median squared norm is
    ln 2 times the mean."""
    norms = [_local_deviation(v.object_points, r) for v, r in zip(views, residuals, strict=True)]
    rms = float(np.sqrt(np.median(np.concatenate(norms) ** 2) / np.log(2)))
    limit = max(CORNER_FACTOR * rms, CORNER_FLOOR_PX)
    # the worst corner of all views that may lose one: over half their corners as detected
    # (detected: by view name) would stay, counting those left out already
    fine = [
        len(n) - int((n > limit).sum()) >= CORNERS_KEPT * detected[v.name] and len(n) > MIN_CORNERS
        for v, n in zip(views, norms, strict=True)
    ]
    worst = (
        max((float(n.max()), k) for k, (n, ok) in enumerate(zip(norms, fine, strict=True)) if ok)
        if any(fine)
        else (0.0, -1)
    )
    out, dropped = [], {}
    for k, (v, n) in enumerate(zip(views, norms, strict=True)):
        bad = (n == n.max()) & (n > limit) & (k == worst[1])
        if not bad.any():
            out.append(v)
            continue
        ids = v.ids if v.ids is not None else np.arange(len(v.image_points))
        out.append(View(v.name, v.image_points[~bad], v.object_points[~bad], ids[~bad]))
        dropped[v.name] = tuple(int(i) for i in ids[bad])
    return out, dropped


def calibrate_mono(
    views: Sequence[View],
    image_size: tuple[int, int],
    model: DistortionModel = "pinhole_k3",
    rejected: Sequence[RejectedView] = (),
    reject_outliers: bool = True,
    dot_radius_mm: float | None = None,
    cross_check: bool = True,
    options: FitOptions = ESTIMATE_ALL,
) -> MonoCalibration:
    """Calibrate, then (with reject_outliers) leave out outlier corners alone (CORNER_FACTOR)
    and drop the worst view while it is a residual outlier (RMS above OUTLIER_FACTOR x the
    median and above OUTLIER_FLOOR_PX), re-solving each time.

    image_size: (width, height). rejected: views already refused at detection, carried into
    the result so the report lists every view. dot_radius_mm (circle grids): the observed
    ellipse centres are corrected to the images of the dot centres, with the calibration
    itself, in two rounds (the ellipse centre is not the image of the circle's centre).
    cross_check: check the stated uncertainty by leaving out one view at a time
    (measurement.calibration.cross_check) and state the larger. options: what is held
    instead of estimated; they set the fewest views (FitOptions.min_views).
    """
    if model not in ("pinhole", "pinhole_k3", "rational", "fisheye"):
        raise InvalidInput(f"unknown distortion model '{model}'")
    options.checked(model)
    least = options.min_views
    kept = list(views)
    out = list(rejected)
    corners: dict[str, tuple[int, ...]] = {}
    detected = {v.name: len(v.image_points) for v in views}
    while True:
        if len(kept) < least:
            why = "; ".join(f"{r.name}: {r.detail}" for r in out[:4])
            more = f" (and {len(out) - 4} more)" if len(out) > 4 else ""
            raise DegenerateFit(
                f"only {len(kept)} usable views (at least {least} needed)"
                + (f"; rejected {why}{more}" if out else ": add views")
            )
        for _ in range(CORNER_ROUNDS if reject_outliers else 0):
            try:
                flexible = _flexible_residuals(kept, image_size, model)
            except DegenerateFit:
                break  # the calibration's own solve below says why
            kept, dropped = _without_outlier_corners(kept, flexible, detected)
            if not dropped:
                break
            for name, ids in dropped.items():
                corners[name] = tuple(sorted(corners.get(name, ()) + ids))
        cal = _solve(kept, image_size, model, options)
        rms = np.array(cal.view_rms)
        worst = int(np.argmax(rms))
        limit = max(OUTLIER_FACTOR * float(np.median(rms)), OUTLIER_FLOOR_PX)
        if not reject_outliers or rms[worst] <= limit or len(kept) < REJECT_FROM_VIEWS:
            observed = list(kept)
            radius = dot_radius_mm or 0.0
            for _ in range(2 if radius else 0):
                kept = [
                    View(
                        v.name,
                        v.image_points - _ellipse_offsets(v, cal, k, radius),
                        v.object_points,
                        v.ids,
                    )
                    for k, v in enumerate(observed)
                ]
                cal = _solve(kept, image_size, model, options)
            if cross_check:
                cal = _model_checked(_cross_checked(cal, kept, model), kept, model)
            kept_names = set(cal.views)
            dropped = {n: ids for n, ids in corners.items() if n in kept_names}
            return replace(cal, rejected=tuple(out), corner_outliers=dropped)
        out.append(
            RejectedView(
                kept[worst].name,
                "residual_outlier",
                f"view RMS {rms[worst]:.3f} px against a median of {np.median(rms):.3f} px",
            )
        )
        del kept[worst]
