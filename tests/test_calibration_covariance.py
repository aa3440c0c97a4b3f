"""The calibration's parameter covariance against the scatter of repeated calibrations."""

import cv2
import numpy as np
import pytest

from app.services.calibration_codec import from_measurement, to_measurement
from measurement.calibration.mono import View, calibrate_mono
from measurement.calibration.reference import reference_plane
from measurement.calibration.stereo import calibrate_stereo
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, CameraPose, PlanePose
from measurement.errors import InvalidInput
from measurement.synthetic.cells import gauging, hole_plate
from measurement.synthetic.targets import _project, random_board_pose

SIGMA_PX = 0.05


def _repeated_calibrations(trials: int) -> tuple[np.ndarray, np.ndarray, dict, tuple]:
    """Parameter vectors (trials, p + 6) of intrinsics + reference plane from corners with
    fresh noise each time, and the first trial's predicted joint covariance."""
    cam = gauging.camera(0.5)
    target = TargetSpec("chessboard", cols=11, rows=8, pitch_mm=20.0)
    rng = np.random.default_rng(0)
    obj = target.object_points()
    clean = [
        _project(cam, *random_board_pose(target, [cam], rng, fill=(0.3, 0.5)), obj)[0]
        for _ in range(10)
    ]
    ref_obj = gauging.CALIBRATION_TARGET.object_points()
    ref_clean = _project(cam, np.eye(3), np.array([-50.0, -35.0, 2.0]), ref_obj)[0]
    size = (cam.intrinsics.width, cam.intrinsics.height)
    rows, first = [], None
    for _ in range(trials):
        views = [
            View(f"v{k}", c + rng.normal(0, SIGMA_PX, c.shape), obj) for k, c in enumerate(clean)
        ]
        # the formal covariance itself (the cross-check may raise it by chance)
        cal = calibrate_mono(views, size, "pinhole", reject_outliers=False, cross_check=False)
        ref = View("ref", ref_clean + rng.normal(0, SIGMA_PX, ref_clean.shape), ref_obj)
        plane, _ = reference_plane(ref, cal.intrinsics, 2.0)
        intr = cal.intrinsics
        rvec = cv2.Rodrigues(plane.R_cam_plane)[0].ravel()
        rows.append(np.r_[intr.parameters(intr.covariance_params), rvec, plane.t_cam_plane])
        if first is None:
            first = (plane.covariance, cal.std, intr.covariance_params)
    return np.array(rows), first[0], first[1], first[2]


def test_joint_covariance_matches_the_scatter_of_repeated_calibrations() -> None:
    X, predicted, opencv_std, names = _repeated_calibrations(120)
    ratio = np.sqrt(np.diag(np.cov(X.T)) / np.diag(predicted))
    # 120 trials: a standard deviation is known to about +-13 % (2 sigma)
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    # and the diagonal is OpenCV's own standard deviations
    for i, n in enumerate(names):
        assert np.sqrt(predicted[i, i]) == pytest.approx(opencv_std[n], rel=1e-3)


def test_camera_parameters_round_trip_and_perturb() -> None:
    cam = gauging.camera(0.25).intrinsics
    names = ("fx", "cy", "k1", "p2")
    values = cam.parameters(names)
    assert np.allclose(values, [cam.camera_matrix[0, 0], cam.camera_matrix[1, 2], -0.03, -0.0001])
    moved = cam.with_parameters(names, values + np.array([1.0, 0.5, 0.001, 1e-5]))
    assert moved.camera_matrix[0, 0] == cam.camera_matrix[0, 0] + 1.0
    assert moved.camera_matrix[1, 2] == cam.camera_matrix[1, 2] + 0.5
    assert moved.dist_coeffs[0] == pytest.approx(-0.029)
    assert moved.dist_coeffs[3] == pytest.approx(-0.0001 + 1e-5)
    assert np.array_equal(moved.dist_coeffs[[1, 2, 4]], cam.dist_coeffs[[1, 2, 4]])


def test_raised_plane_moves_towards_the_camera() -> None:
    R = cv2.Rodrigues(np.array([np.pi, 0.0, 0.0]))[0]  # board Z pointing away from the camera
    plane = PlanePose(R, np.array([0.0, 0.0, 800.0]))
    up = plane.raised(9.0)
    assert up.t_cam_plane[2] == pytest.approx(791.0)
    flipped = PlanePose(np.eye(3), np.array([0.0, 0.0, 800.0]))
    assert flipped.raised(9.0).t_cam_plane[2] == pytest.approx(791.0)


def test_plane_covariance_must_match_the_camera() -> None:
    cam = gauging.camera(0.25).intrinsics
    with pytest.raises(InvalidInput, match="covariance"):
        Calibration({"c1": cam}, {"c1": PlanePose(np.eye(3), np.ones(3), np.eye(6))})


def test_stereo_pose_covariance_matches_the_scatter_of_repeated_stereo_calibrations() -> None:
    """The pose of the paper-000 pair (quarter scale) from noisy exact corners, 60 times: the
    stated covariance (its own noise and the intrinsics' share) against the scatter of the
    pose, and of both cameras' parameters, in the covariance's own parametrisation."""
    cams = hole_plate.rig(0.25)
    target = hole_plate.CALIBRATION_BOARD
    obj = target.object_points()
    rng = np.random.default_rng(0)
    poses = [random_board_pose(target, list(cams), rng) for _ in range(10)]
    size = (cams[0].intrinsics.width, cams[0].intrinsics.height)
    rows, first = [], None
    for _ in range(60):
        views = {c.role: [] for c in cams}
        for k, (R, t) in enumerate(poses):
            for c in cams:
                px = _project(c, R, t, obj)[0]
                views[c.role].append(View(f"v{k}", px + rng.normal(0, 0.1, px.shape), obj))
        mono = {
            r: calibrate_mono(v, size, "pinhole_k3", reject_outliers=False, cross_check=False)
            for r, v in views.items()
        }
        pair = calibrate_stereo(
            list(zip(views["left"], views["right"], strict=True)), mono["left"], mono["right"]
        )
        intr = [mono[r].intrinsics for r in ("left", "right")]
        rows.append(
            np.r_[
                cv2.Rodrigues(pair.R)[0].ravel(),
                pair.t,
                *(i.parameters(i.covariance_params) for i in intr),
            ]
        )
        first = first if first is not None else pair.pose_covariance
    ratio = np.sqrt(np.diag(np.cov(np.array(rows).T)) / np.diag(first))
    # 60 trials: a standard deviation is known to about +-18 % (2 sigma)
    assert np.all((ratio > 0.72) & (ratio < 1.3)), ratio
    pose = Calibration(
        {c.role: i for c, i in zip(cams, intr, strict=True)},
        poses={"right": CameraPose("left", pair.R, pair.t, first)},
    )
    assert pose.poses["right"].covariance.shape == (24, 24)
    stored = to_measurement(from_measurement(pose))  # as a calibration session stores it
    assert np.array_equal(stored.poses["right"].covariance, first)
    with pytest.raises(InvalidInput, match="must be 24x24"):
        Calibration(
            pose.cameras, poses={"right": CameraPose("left", pair.R, pair.t, first[:6, :6])}
        )
