"""Drift checks on exact board corners with 0.1 px noise (no rendering): a few views taken
now against the calibration of the rig that took them, unchanged, refocused or bumped."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from measurement.calibration.drift import check_drift
from measurement.calibration.mono import View
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, CameraPose
from measurement.errors import InvalidInput
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import _project, random_board_pose

TARGET = TargetSpec()
CAMS = calibration_rig(2)
# the calibration the checks are against: the rig as it was built
TRUTH = Calibration(
    {c.role: c.intrinsics for c in CAMS},
    {},
    {
        "right": CameraPose(
            "left", CAMS[1].R_world_cam.T, -CAMS[1].R_world_cam.T @ CAMS[1].t_world_cam
        )
    },
)


def _views(
    cams: list[RigCamera],
    n: int,
    seed: int,
    noise_px: float = 0.1,
    tilt_max_deg: float = 40,
    posed_by: list[RigCamera] | None = None,
) -> dict[str, dict[str, View]]:
    """n shots of exact corners with noise, the boards placed for ``posed_by`` (default: the
    cameras that see them)."""
    rng = np.random.default_rng(seed)
    obj = TARGET.object_points()
    poses = [
        random_board_pose(
            TARGET, posed_by or cams, rng, fill=(0.45, 0.7), tilt_max_deg=tilt_max_deg
        )
        for _ in range(n)
    ]
    return {
        c.role: {
            f"s{k}": View(
                f"{c.role}{k}",
                _project(c, R, t, obj)[0] + rng.normal(0, noise_px, (len(obj), 2)),
                obj,
            )
            for k, (R, t) in enumerate(poses)
        }
        for c in cams
    }


def _refocused(cam: RigCamera, factor: float) -> RigCamera:
    K = cam.intrinsics.camera_matrix.copy()
    K[0, 0] *= factor
    K[1, 1] *= factor
    return replace(cam, intrinsics=replace(cam.intrinsics, camera_matrix=K))


def test_an_unchanged_pair_is_stable() -> None:
    check = check_drift(_views(CAMS, 5, 1), TRUTH, {"left": 0.14, "right": 0.14})
    assert check.verdict == "stable", check.rule
    pair = check.pairs[("left", "right")]
    assert pair.shots == 5 and pair.epipolar_rms_px < 0.2
    assert pair.rotation_deg < 0.05


def test_a_camera_turned_on_its_mount_drifts() -> None:
    turn = cv2.Rodrigues(np.array([np.radians(0.05), 0.0, 0.0]))[0]  # 0.05 deg about x
    bumped = [CAMS[0], replace(CAMS[1], R_world_cam=CAMS[1].R_world_cam @ turn)]
    check = check_drift(_views(bumped, 5, 2), TRUTH)
    assert check.verdict == "drifting", check.rule
    assert check.pairs[("left", "right")].epipolar_rms_px > 0.5
    assert "left-right: epipolar error" in check.rule and check.drift_px > 0.5


def test_a_single_camera_refocused_by_three_percent_drifts() -> None:
    views = _views([_refocused(CAMS[0], 1.03)], 6, 3)
    check = check_drift(views, TRUTH, {"left": 0.14})
    cam = check.cameras["left"]
    assert check.verdict == "drifting", check.rule
    assert cam.shift_px is not None and cam.shift_sigma_px is not None
    assert cam.shift_px > 3 * cam.shift_sigma_px and cam.shift_px > 0.5
    assert abs(cam.refit["fx"] / CAMS[0].intrinsics.camera_matrix[0, 0] - 1.03) < 0.01


def test_a_few_views_of_a_single_camera_say_what_they_cannot_see() -> None:
    """Four views pin the focal length to a few tenths of a percent: a pixel at the image's
    corners. The check says so instead of calling the camera stable."""
    check = check_drift(_views([CAMS[0]], 4, 4), TRUTH, {"left": 0.14})
    assert check.verdict == "inconclusive"
    assert "not the 0.5 px limit" in check.rule and "add views" in check.rule


def test_views_that_no_longer_fit_the_lens_model_drift() -> None:
    lens = replace(CAMS[0].intrinsics, dist_coeffs=np.array([0.3, 0.0, 0.0, 0.0, 0.0]))
    check = check_drift(_views([replace(CAMS[0], intrinsics=lens)], 2, 5), TRUTH, {"left": 0.14})
    assert check.verdict == "drifting" and "refocused or another lens" in check.rule
    assert "too few to refit" in check.rule


def test_a_wrong_alarm_limit_or_camera_is_refused() -> None:
    views = _views([CAMS[0]], 3, 6)
    with pytest.raises(InvalidInput, match="alarm limit"):
        check_drift(views, TRUTH, alarm_px=float("nan"))
    with pytest.raises(InvalidInput, match="no camera 'c9'"):
        check_drift({"c9": views["left"]}, TRUTH)


def test_both_cameras_refocused_alike_show_in_the_board_size() -> None:
    """The epipolar lines hardly move when both cameras change focal length together; the
    board triangulated with the old calibration comes out the wrong size."""
    views = _views([_refocused(c, 1.01) for c in CAMS], 3, 7)
    check = check_drift(views, TRUTH)
    pair = check.pairs[("left", "right")]
    assert pair.epipolar_rms_px < 0.25 and abs(pair.scale_error) > 0.005
    assert check.verdict == "drifting" and "board size" in check.rule


def test_a_baseline_that_changed_length_drifts() -> None:
    shifted = [CAMS[0], replace(CAMS[1], t_world_cam=CAMS[1].t_world_cam * (125 / 120))]
    check = check_drift(_views(shifted, 4, 8), TRUTH)
    pair = check.pairs[("left", "right")]
    assert pair.translation_mm > 3 and pair.scale_error < -0.02
    assert check.verdict == "drifting"


def test_partial_and_missing_views_are_checked_for_what_they_show() -> None:
    views = _views(CAMS, 4, 9)
    v = views["right"]["s1"]
    keep = np.arange(len(v.image_points)) != 7
    views["right"]["s1"] = View(
        v.name, v.image_points[keep], v.object_points[keep], np.nonzero(keep)[0]
    )
    check = check_drift(views, TRUTH)
    assert check.pairs[("left", "right")].shots == 4 and check.verdict == "stable", check.rule
    only_left = check_drift({"left": views["left"]}, TRUTH)
    assert only_left.verdict == "inconclusive" and "right: no view of the board" in only_left.rule


def test_a_pair_that_cannot_see_a_common_refocus_does_not_vouch_for_it() -> None:
    """Parallel cameras and boards seen nearly flat on: both focal lengths 2 % longer give
    images of the same board a little nearer, which neither the epipolar lines nor the
    board's size show, and a few views cannot refit. Not stable."""
    parallel = [CAMS[0], replace(CAMS[1], R_world_cam=np.eye(3))]
    truth = Calibration(
        {c.role: c.intrinsics for c in CAMS},
        {},
        {"right": CameraPose("left", np.eye(3), -parallel[1].t_world_cam)},
    )
    refocused = [_refocused(c, 1.02) for c in parallel]
    views = _views(refocused, 4, 10, tilt_max_deg=5, posed_by=parallel)
    check = check_drift(views, truth)
    assert check.verdict != "stable", check.rule
    assert check.pairs[("left", "right")].focus_response_px < 0.1
    assert "hardly shows a common refocus" in check.rule


def test_noisier_corners_raise_no_alarm_on_an_unchanged_pair() -> None:
    """Real chessboard corners are 0.3-0.5 px off: the epipolar test allows for the noise
    the views themselves show."""
    check = check_drift(_views(CAMS, 4, 11, noise_px=0.4), TRUTH)
    pair = check.pairs[("left", "right")]
    assert pair.epipolar_rms_px > 0.5 and pair.epipolar_excess_px < 0.25
    assert check.verdict == "stable", check.rule
