"""A whole calibration session: detect targets in every image, reject unusable views with
the reason, calibrate each camera, then the pairs; a rig of three or more pinhole cameras is
then solved as one bundle adjustment, with the pairwise loop closure as its check; find the
reference plane, and grade the result."""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from measurement.calibration.bundle import BundleAdjustment, bundle_adjust
from measurement.calibration.detect import TargetRejected, detect_target
from measurement.calibration.mono import (
    ESTIMATE_ALL,
    DistortionModel,
    FitOptions,
    MonoCalibration,
    RejectedView,
    View,
    calibrate_mono,
)
from measurement.calibration.quality import Quality, assess
from measurement.calibration.reference import reference_plane
from measurement.calibration.stereo import StereoCalibration, calibrate_stereo, loop_closure
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, CameraIntrinsics, CameraPose, PlanePose, RigSolution
from measurement.errors import DegenerateFit, InvalidInput
from measurement.pose import Pose, rotation_angle_deg
from measurement.progress import Progress

Mode = Literal["mono", "stereo", "multi", "reference_plane"]
BLUR_FACTOR = 0.35  # a view whose sharpness is below this fraction of the median is blurred
REFERENCE_PREFIX = "ref"
ROW_ERROR_USABLE_PX, ROW_ERROR_POOR_PX = 0.2, 0.5
LOOP_USABLE_DEG, LOOP_USABLE_MM = 0.1, 1.0
# the joint fit may fit each camera a little worse than its own calibration; much worse means
# the cameras did not see one rigid scene (a camera or the board moved between the images)
BUNDLE_RMS_USABLE = 1.5
# what a measurement wants of the principal point; chessboard corners often miss it (the
# rendered benchmark: errors up to 0.5 px, consistent with the stated sigma; circle grids
# under 0.1 px)
PRINCIPAL_POINT_GOAL_PX = 0.3
VERDICTS = ("good", "usable", "poor")
CIRCLE_KINDS = ("circles", "asymmetric_circles")


@dataclass(frozen=True, eq=False)
class Shot:
    """One image of one camera; shots with the same ``key`` across cameras were taken
    together (a stereo pair)."""

    key: str
    name: str
    pixels: np.ndarray
    target: int = 0  # which of the session's targets it shows


@dataclass(frozen=True)
class CameraResult:
    calibration: MonoCalibration
    quality: Quality


@dataclass(frozen=True)
class SessionResult:
    """cameras by role; stereo by (first role, other role), the other camera's pose in the
    first one's frame; loop: (deg, mm) for 3+ cameras; bundle: the joint solution of a rig
    of 3+ pinhole cameras (what the rig's calibration is; the pairs are its check);
    reference planes by role."""

    cameras: dict[str, CameraResult]
    stereo: dict[tuple[str, str], StereoCalibration] = field(default_factory=dict)
    loop: tuple[float, float] | None = None
    reference_planes: dict[str, PlanePose] = field(default_factory=dict)
    reference_rms: dict[str, float] = field(default_factory=dict)
    verdict: str = "good"
    rule: str = ""
    advice: tuple[str, ...] = ()
    # by camera pair: the images of either camera with no image of the other taken with it
    unpaired: dict[tuple[str, str], tuple[str, ...]] = field(default_factory=dict)
    bundle: BundleAdjustment | None = None

    def rig(
        self, pairwise: bool = False
    ) -> tuple[dict[str, CameraIntrinsics], dict[str, CameraPose]]:
        """The rig's calibration: each camera's intrinsics and each further camera's pose in
        the first camera's frame; the bundle's where there is one (and not ``pairwise``),
        else each camera's own and the first camera's pairs."""
        if self.bundle is not None and not pairwise:
            return dict(self.bundle.intrinsics), dict(self.bundle.poses)
        first = next(iter(self.cameras))
        return (
            {role: c.calibration.intrinsics for role, c in self.cameras.items()},
            {
                b: CameraPose(a, s.R, s.t, s.pose_covariance)
                for (a, b), s in self.stereo.items()
                if a == first
            },
        )

    def rig_solution(self, pairwise: bool = False) -> RigSolution | None:
        """How the rig of 3+ cameras was solved, with its loop closure (None: fewer
        cameras); pairwise: as if the bundle had not been run (for comparisons)."""
        if self.loop is None:
            return None
        if self.bundle is None or pairwise:
            return RigSolution("pairwise", *self.loop)
        b = self.bundle
        return RigSolution("bundle", *self.loop, b.parameters, b.covariance)

    def rig_calibration(self, pairwise: bool = False) -> Calibration:
        """The rig's calibration as measurements take it (pairwise: the cameras' own
        calibrations and the first camera's pairs, even where a bundle was solved)."""
        intrinsics, poses = self.rig(pairwise)
        return Calibration(intrinsics, self.reference_planes, poses, self.rig_solution(pairwise))

    def pair_pose(self, a: str, b: str) -> Pose:
        """Camera b in camera a's frame (x_b = R x_a + t), as the rig's calibration has it."""
        if self.bundle is None:
            return Pose(self.stereo[(a, b)].R, self.stereo[(a, b)].t)
        poses = self.bundle.poses
        pa, pb = (
            Pose(poses[r].R_cam_ref, poses[r].t_cam_ref)
            if r in poses
            else Pose(np.eye(3), np.zeros(3))
            for r in (a, b)
        )
        return pb.compose(pa.inverse())

    def against_pairwise(self) -> dict[str, tuple[float, float]]:
        """By further camera: how far (deg, mm) the bundle's pose lies from the pairwise one."""
        if self.bundle is None:
            return {}
        first = next(iter(self.cameras))
        out = {}
        for role, pose in self.bundle.poses.items():
            pair = self.stereo[(first, role)]
            out[role] = (
                rotation_angle_deg(pose.R_cam_ref @ pair.R.T),
                float(np.linalg.norm(pose.t_cam_ref - pair.t)),
            )
        return out


def _detect_all(
    shots: Sequence[Shot],
    targets: Sequence[TargetSpec],
    progress: Progress,
    done: int,
    total: int,
) -> tuple[dict[str, View], list[RejectedView], dict[str, float]]:
    views: dict[str, View] = {}
    rejected: list[RejectedView] = []
    sharp: dict[str, float] = {}
    for k, shot in enumerate(shots):
        progress(0.6 * (done + k) / total, f"detecting targets ({done + k + 1}/{total})")
        target = targets[shot.target]
        try:
            det = detect_target(shot.pixels, target)
        except TargetRejected as exc:
            rejected.append(RejectedView(shot.name, exc.reason, str(exc)))
            continue
        obj = target.object_points()
        pts_obj = obj if det.ids is None else obj[det.ids]
        views[shot.key] = View(shot.name, det.points, pts_obj, det.ids)
        sharp[shot.key] = det.sharpness
    # sharpness falls with the size of the squares in the image: each target's views are
    # judged against their own median
    shows = {shot.key: shot.target for shot in shots}
    for index in {shows[k] for k in sharp}:
        mine = {k: s for k, s in sharp.items() if shows[k] == index}
        median = float(np.median(list(mine.values())))
        for key, s in mine.items():
            if s < BLUR_FACTOR * median:
                v = views.pop(key)
                rejected.append(
                    RejectedView(
                        v.name,
                        "blurred",
                        f"sharpness {s:.0f} against a median of "
                        f"{median:.0f}: out of focus or moving",
                    )
                )
    return views, rejected, sharp


def _as_solved(views: dict[str, View], cal: MonoCalibration) -> dict[str, View]:
    """The views the camera's calibration kept, with the image points it solved with
    (circle grids: corrected to the dot centres), keyed like ``views``."""
    by_name = {v.name: v for v in cal.solved_views()}
    return {key: by_name[v.name] for key, v in views.items() if v.name in by_name}


def _grade(
    cameras: Mapping[str, CameraResult],
    stereo: Mapping[tuple[str, str], StereoCalibration],
    loop: tuple[float, float] | None,
    unpaired: Mapping[tuple[str, str], tuple[str, ...]],
    bundle: BundleAdjustment | None,
    targets: Sequence[TargetSpec],
) -> tuple[str, str, tuple[str, ...]]:
    """The session's verdict (the worst of its parts), the rules that decided it, advice."""
    verdict, rules, advice = "good", [], []
    for role, cam in cameras.items():
        verdict = _worse(verdict, cam.quality.verdict)
        rules.append(f"{role}: {cam.quality.verdict} ({cam.quality.rule})")
        advice += [f"{role}: {a}" for a in cam.quality.advice]
        sigma = max(cam.quality.std.get("cx", 0.0), cam.quality.std.get("cy", 0.0))
        chessboards = any(t.kind == "chessboard" for t in targets)
        if chessboards and sigma > PRINCIPAL_POINT_GOAL_PX:
            advice.append(
                f"{role}: the principal point is known to {sigma:.2f} px (1 sigma; the goal is "
                f"{PRINCIPAL_POINT_GOAL_PX} px): add views tilted 40-45 degrees whose board "
                "reaches the image's corners, or calibrate with a circle grid, whose dot "
                "centres are found about three times more precisely than chessboard corners "
                "(`python -m bench calibration`)"
            )
    for (a, b), s in stereo.items():
        level = (
            "poor"
            if s.row_error_rms > ROW_ERROR_POOR_PX
            else "usable"
            if s.row_error_rms > ROW_ERROR_USABLE_PX
            else "good"
        )
        verdict = _worse(verdict, level)
        rules.append(f"{a}-{b}: rectified row error {s.row_error_rms:.3f} px ({level})")
    if loop is not None:
        level = "usable" if loop[0] > LOOP_USABLE_DEG or loop[1] > LOOP_USABLE_MM else "good"
        verdict = _worse(verdict, level)
        rules.append(f"loop closure {loop[0]:.4f} deg, {loop[1]:.3f} mm ({level})")
        if level != "good" and bundle is None:
            advice.append("pairwise calibrations disagree: add views seen by all cameras")
    if bundle is not None:
        own = max(c.calibration.rms for c in cameras.values())
        level = "usable" if bundle.rms > BUNDLE_RMS_USABLE * own else "good"
        verdict = _worse(verdict, level)
        rules.append(
            f"bundle adjustment RMS {bundle.rms:.3f} px over {bundle.shots} shots against "
            f"{own:.3f} px for the worst camera alone ({level})"
        )
        if level != "good":
            advice.append(
                "the cameras do not agree on one rigid scene: check that no camera moved "
                "during the capture and that each shot's images were taken together"
            )
        if bundle.rejected:
            advice.append(
                f"{', '.join(v.name for v in bundle.rejected)}: left out of the bundle "
                "adjustment, the board moved or the image belongs to another shot"
            )
    for (a, b), names in unpaired.items():
        if names:
            advice.append(
                f"{', '.join(names)}: no image of the other camera of the pair {a}-{b} was "
                "taken with it, so it is not used for that pair; upload both images of each "
                "pair, named alike (left03.png, right03.png)"
            )
    return verdict, "; ".join(rules), tuple(advice)


def _unpaired(first: Sequence[Shot], second: Sequence[Shot]) -> tuple[str, ...]:
    """The names of the shots of either camera whose key the other camera's shots lack."""
    a, b = {s.key for s in first}, {s.key for s in second}
    return tuple(s.name for s in first if s.key not in b) + tuple(
        s.name for s in second if s.key not in a
    )


def _worse(a: str, b: str) -> str:
    return max(a, b, key=VERDICTS.index)


def checked_targets(targets: Sequence[TargetSpec]) -> tuple[TargetSpec, ...]:
    """The targets of one session, refused where they cannot share it: several targets
    must each count their points one way only (no centrosymmetric one: which board a view
    shows and which end it counted from are told by the points' order), and circle grids,
    whose centres are corrected with the dot radius, share one radius and no session with
    other kinds."""
    if not targets:
        raise InvalidInput("a calibration needs a target")
    if len(targets) > 1:
        if sum(t.kind == "charuco" for t in targets) > 1:
            raise InvalidInput(
                "two ChArUco boards would share the same marker ids: a view of one could be "
                "taken for the other; use one ChArUco board with other kinds of target"
            )
        turned = [k for k, t in enumerate(targets) if t.centrosymmetric]
        if turned:
            raise InvalidInput(
                f"target {turned[0]} looks the same turned by half a turn (odd x odd chessboard "
                "corners, a symmetric circle grid): with several targets in a session each "
                "must be told apart by its points' order; use an asymmetric grid or even x "
                "odd corners"
            )
        circle = [t.kind in CIRCLE_KINDS for t in targets]
        if any(circle) and (not all(circle) or len({t.dot_radius_mm for t in targets}) > 1):
            raise InvalidInput(
                "circle grids share a session only with circle grids of the same dot radius "
                "(their centres are corrected with it)"
            )
    return tuple(targets)


def _pairs(
    roles: Sequence[str],
    solved: Mapping[str, Mapping[str, View]],
    shown: Mapping[str, Mapping[str, int]],
    cameras: Mapping[str, CameraResult],
    board: np.ndarray | None,
) -> tuple[dict[tuple[str, str], StereoCalibration], dict[tuple[str, str], tuple[str, ...]]]:
    """The first camera with each other one (and the second with the third), from the shots
    both saw showing the same target; and by pair, the shots whose views show two."""
    pairs_of = [(roles[0], r) for r in roles[1:]]
    if len(roles) >= 3:
        pairs_of.append((roles[1], roles[2]))
    stereo, mixed = {}, {}
    for a, b in pairs_of:
        keys = sorted(set(solved[a]) & set(solved[b]))
        other = [k for k in keys if shown[a][k] != shown[b][k]]
        if other:
            mixed[(a, b)] = tuple(f"{solved[a][k].name}+{solved[b][k].name}" for k in other)
            if len(keys) - len(other) < 3:
                raise DegenerateFit(
                    f"pair {a}-{b}: only {len(keys) - len(other)} shots show one target in both "
                    f"images (at least 3 needed); {', '.join(mixed[(a, b)])} show two"
                )
        stereo[(a, b)] = calibrate_stereo(
            [(solved[a][k], solved[b][k]) for k in keys if k not in other],
            cameras[a].calibration,
            cameras[b].calibration,
            board,
        )
    return stereo, mixed


def _bundled(
    roles: Sequence[str],
    solved: Mapping[str, Mapping[str, View]],
    shown: Mapping[str, Mapping[str, int]],
    cameras: Mapping[str, CameraResult],
    stereo: Mapping[tuple[str, str], StereoCalibration],
    board: np.ndarray | None,
) -> tuple[BundleAdjustment | None, str]:
    """The rig as one bundle adjustment of the shots whose views all show one target, or
    None and why it failed (the pairwise rig stands)."""
    one_target = {
        r: {
            k: v
            for k, v in solved[r].items()
            if len({shown[o][k] for o in roles if k in shown[o]}) == 1
        }
        for r in roles
    }
    try:
        bundle = bundle_adjust(
            roles,
            one_target,
            {r: c.calibration for r, c in cameras.items()},
            {b: Pose(stereo[(roles[0], b)].R, stereo[(roles[0], b)].t) for b in roles[1:]},
            board,
        )
    except (DegenerateFit, np.linalg.LinAlgError) as exc:
        return None, f"the bundle adjustment failed ({exc}): the pairwise calibrations are stored"
    return bundle, ""


def _shown(
    shots: Mapping[str, Sequence[Shot]], targets: Sequence[TargetSpec]
) -> dict[str, dict[str, int]]:
    """Which target each shot of each camera shows, by role and key."""
    for mine in shots.values():
        for shot in mine:
            if not 0 <= shot.target < len(targets):
                raise InvalidInput(f"{shot.name}: there is no target {shot.target}")
    return {role: {shot.key: shot.target for shot in mine} for role, mine in shots.items()}


def run_session(
    shots: Mapping[str, Sequence[Shot]],
    target: TargetSpec | Sequence[TargetSpec],
    model: DistortionModel,
    mode: Mode,
    image_sizes: Mapping[str, tuple[int, int]],
    progress: Progress,
    options: FitOptions = ESTIMATE_ALL,
    models: Mapping[str, DistortionModel] | None = None,
) -> SessionResult:
    """shots: by camera role, first role first; target: the session's target, or its
    targets (checked_targets), which each shot names by index. In reference_plane mode,
    shots whose name
    starts with 'ref' show the target lying on the measuring plane; they give the plane and
    take no part in the intrinsics. options: what every camera holds instead of estimating;
    models: a camera's own model where it is not ``model``."""
    roles = list(shots)
    targets = checked_targets([target] if isinstance(target, TargetSpec) else target)
    shown = _shown(shots, targets)  # a pair's views must show the same target
    first = targets[0]
    # a board that looks the same turned by half a turn: its points, to count views alike
    # (checked_targets allows one only where it is the session's only target)
    board = first.object_points() if first.centrosymmetric else None
    # circle grids: correct ellipse centres to dot centres (needs the printed dot radius,
    # which all the session's circle grids share)
    dot_radius = first.dot_radius_mm if first.kind in CIRCLE_KINDS else None
    if mode in ("stereo", "multi") and len(roles) < 2:
        raise InvalidInput(f"{mode} calibration needs images of at least 2 cameras")
    if mode == "stereo" and len(roles) != 2:
        raise InvalidInput(f"stereo calibration takes 2 cameras, got {len(roles)}")
    total = sum(len(s) for s in shots.values())
    done = 0
    detected: dict[str, dict[str, View]] = {}
    refused: dict[str, list[RejectedView]] = {}
    for role in roles:
        views, rejected, _ = _detect_all(shots[role], targets, progress, done, total)
        done += len(shots[role])
        detected[role], refused[role] = views, rejected
    result_cams: dict[str, CameraResult] = {}
    planes: dict[str, PlanePose] = {}
    plane_rms: dict[str, float] = {}
    for k, role in enumerate(roles):
        progress(0.6 + 0.3 * k / len(roles), f"calibrating camera {role}")
        views = detected[role]
        ref_keys = (
            [key for key, v in views.items() if v.name.lower().startswith(REFERENCE_PREFIX)]
            if mode == "reference_plane"
            else []
        )
        intrinsic_views = [v for key, v in views.items() if key not in ref_keys]
        cal = calibrate_mono(
            intrinsic_views,
            image_sizes[role],
            (models or {}).get(role, model),
            refused[role],
            dot_radius_mm=dot_radius,
            options=options,
        )
        result_cams[role] = CameraResult(
            cal,
            assess(
                cal,
                image_sizes[role],
                [v.image_points for v in intrinsic_views if v.name in cal.views],
            ),
        )
        if mode == "reference_plane":
            if not ref_keys:
                raise InvalidInput(
                    f"reference_plane calibration needs a view of camera '{role}' named "
                    f"'{REFERENCE_PREFIX}...' showing the target on the measuring plane"
                )
            planes[role], plane_rms[role] = reference_plane(
                views[ref_keys[-1]], cal.intrinsics, targets[shown[role][ref_keys[-1]]].thickness_mm
            )
    stereo: dict[tuple[str, str], StereoCalibration] = {}
    unpaired: dict[tuple[str, str], tuple[str, ...]] = {}
    mixed: dict[tuple[str, str], tuple[str, ...]] = {}  # pairs whose views show two targets
    solved = {r: _as_solved(detected[r], result_cams[r].calibration) for r in roles}
    if len(roles) >= 2 and mode in ("stereo", "multi"):
        progress(0.9, "calibrating camera pairs")
        stereo, mixed = _pairs(roles, solved, shown, result_cams, board)
        unpaired = {(a, b): _unpaired(shots[a], shots[b]) for a, b in stereo}
    loop = None
    if len(roles) >= 3 and mode == "multi":
        s12, s13, s23 = (
            stereo[(roles[0], roles[1])],
            stereo[(roles[0], roles[2])],
            stereo[(roles[1], roles[2])],
        )
        loop = loop_closure(s12.R, s12.t, s23.R, s23.t, s13.R, s13.t)
    bundle, not_bundled = None, ""
    if loop is not None and all(
        c.calibration.intrinsics.model == "pinhole" for c in result_cams.values()
    ):
        progress(0.95, "bundle adjustment of all cameras")
        bundle, not_bundled = _bundled(roles, solved, shown, result_cams, stereo, board)
    verdict, rule, advice = _grade(result_cams, stereo, loop, unpaired, bundle, targets)
    for (a, b), names in mixed.items():
        advice = (
            *advice,
            f"{', '.join(names)}: the two images show different targets, so they are not "
            f"used for the pair {a}-{b}; name each shot's images alike only when they show "
            "one target",
        )
    if not_bundled:
        verdict, advice = _worse(verdict, "usable"), (*advice, not_bundled)
        rule += f"; {not_bundled}"
    progress(1.0, "done")
    return SessionResult(
        result_cams,
        stereo,
        loop,
        planes,
        plane_rms,
        verdict,
        rule,
        advice,
        unpaired,
        bundle,
    )
