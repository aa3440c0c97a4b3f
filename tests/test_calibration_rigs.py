"""Calibration of the other rigs and targets against exact synthetic truth: three cameras, a
fisheye pair, circle grids, ChArUco boards with partial views. (Apart from
test_calibration.py so that the two files run on two cores side by side.)"""

from types import SimpleNamespace

import numpy as np
import pytest

from app.services.calibration_codec import from_measurement, to_measurement
from measurement.calibration.cross_check import CORE
from measurement.calibration.detect import detect_target
from measurement.calibration.mono import View
from measurement.calibration.session import Shot, run_session
from measurement.calibration.target import TargetSpec
from measurement.camera import project_points
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import calibration_views
from tests.test_calibration import NOISE, SIZE, TARGET, no_progress, shots_by_role


def test_three_cameras_close_the_loop() -> None:
    cams = calibration_rig(3, scale=0.5)
    views = calibration_views(
        TARGET, cams, 10, NOISE, np.random.default_rng(5), tilt_max_deg=40, fill=(0.45, 0.7)
    )
    shots = shots_by_role(cams, views, sep="_")
    res = run_session(
        shots, TARGET, "pinhole", "multi", {c.role: (640, 480) for c in cams}, no_progress
    )
    deg, mm = res.loop
    assert deg < 0.05 and mm < 0.5
    s13 = res.stereo[("c1", "c3")]
    assert abs(s13.baseline_mm - 120.0) < 0.5
    # the rig's calibration is the bundle's: every shot seen by all three, nothing left out
    assert res.bundle is not None and res.bundle.shots == 10 and not res.bundle.rejected
    assert res.bundle.rms < 1.5 * max(c.calibration.rms for c in res.cameras.values())
    intrinsics, poses = res.rig()
    assert intrinsics == res.bundle.intrinsics and set(poses) == {"c2", "c3"}
    for cam in cams[1:]:
        truth = -cam.R_world_cam.T @ cam.t_world_cam
        sd = res.bundle.std(cam.role)
        err = poses[cam.role].t_cam_ref - truth
        assert np.all(np.abs(err) < 4 * np.array([sd["tx"], sd["ty"], sd["tz"]])), err
    assert "bundle adjustment RMS" in res.rule
    # what a measurement gets: the bundle with its joint covariance and the loop as its check,
    # kept through the stored JSON; pairwise: the pairs' poses, no joint covariance
    stored = to_measurement(from_measurement(res.rig_calibration()))
    assert stored.rig is not None and stored.rig.method == "bundle"
    assert (stored.rig.loop_deg, stored.rig.loop_mm) == res.loop
    assert stored.rig.covariance is not None
    assert np.allclose(stored.rig.covariance, res.bundle.covariance)
    assert "c3.tz" in stored.rig.parameters
    pairwise = res.rig_calibration(pairwise=True)
    assert pairwise.rig is not None and pairwise.rig.method == "pairwise"
    assert pairwise.rig.covariance is None
    assert np.allclose(pairwise.poses["c3"].t_cam_ref, res.stereo[("c1", "c3")].t)


def test_fisheye_pair() -> None:
    """1280 x 960 fisheye pair (measured: f 0.02 %, principal point 0.06 px, baseline
    0.04 %, rectified rows 0.10 px; at 640 x 480 the boards get too small for this lens)."""
    cams = calibration_rig(2, fisheye=True)
    views = calibration_views(
        TARGET, cams, 16, NOISE, np.random.default_rng(8), tilt_max_deg=45, fill=(0.45, 0.7)
    )
    shots = shots_by_role(cams, views)
    res = run_session(shots, TARGET, "fisheye", "stereo", {c.role: SIZE for c in cams}, no_progress)
    for cam in cams:
        cal = res.cameras[cam.role].calibration
        intr = cal.intrinsics
        assert intr.model == "fisheye"
        assert abs(intr.camera_matrix[0, 0] / cam.intrinsics.camera_matrix[0, 0] - 1) < 1e-3
        # no formal covariance for this model: the leave-one-view-out one is stated (0.03 to
        # 0.06 px here; the focal length's remaining 0.02 % error is a bias all the views
        # share, which no spread over them shows: `python -m bench calibration` reports it)
        assert intr.covariance is not None and intr.covariance_params[:4] == CORE
        for name in CORE:
            assert 0.005 < cal.std[name] < 0.5, (name, cal.std[name])
        assert "0.000 %" not in res.cameras[cam.role].quality.rule
    s = res.stereo[("left", "right")]
    assert abs(s.baseline_mm / 120.0 - 1) < 1e-3 and s.row_error_rms < 0.2


def test_circle_grid_centres_are_corrected_for_perspective() -> None:
    """Dot centres come from subpixel rims and an ellipse fit, then are moved from the
    ellipse centre to the image of the dot's centre: 0.06 px from the truth before, under
    0.01 px after; the principal point lands within 0.3 px."""
    from measurement.calibration.mono import _ellipse_offsets

    cam = calibration_rig(1)[0]
    target = TargetSpec("circles", 7, 6, 20.0, dot_radius_mm=6.0)
    views = calibration_views(
        target, [cam], 14, NOISE, np.random.default_rng(3), tilt_max_deg=45, fill=(0.45, 0.7)
    )
    shots = [Shot(f"{k}", f"{k}.png", v.frames["c1"]) for k, v in enumerate(views)]
    res = run_session({"c1": shots}, target, "pinhole", "mono", {"c1": SIZE}, no_progress)
    cal = res.cameras["c1"].calibration
    raw, corrected = [], []
    for k, v in enumerate(views):
        obs = detect_target(v.frames["c1"], target).points
        truth = np.array(v.truth["image_points"]["c1"])
        off = _ellipse_offsets(View(str(k), obs, target.object_points()), cal, k, 6.0)
        raw.append(obs - truth)
        corrected.append(obs - off - truth)
    assert np.sqrt(np.mean(np.concatenate(raw) ** 2)) > 0.03
    assert np.sqrt(np.mean(np.concatenate(corrected) ** 2)) < 0.01
    K, K0 = cal.intrinsics.camera_matrix, cam.intrinsics.camera_matrix
    assert np.hypot(K[0, 2] - K0[0, 2], K[1, 2] - K0[1, 2]) < 0.3
    assert abs(K[0, 0] / K0[0, 0] - 1) < 2e-4


def test_charuco_partial_views_calibrate_a_pair() -> None:
    """ChArUco corners are identified by their markers, so views that show part of the board
    count, and a stereo pair uses the corners both cameras saw."""
    target = TargetSpec("charuco", 9, 6, 25.0)
    cams = calibration_rig(2, scale=0.5)
    views = calibration_views(
        target, cams, 10, NOISE, np.random.default_rng(12), tilt_max_deg=40, fill=(0.45, 0.7)
    )
    cut = views[0].frames["left"].copy()
    cut[:, :250] = 90  # the left part of the board hidden in one image
    shots = shots_by_role(cams, views)
    shots["left"][0] = Shot("00", "left00.png", cut)
    partial = detect_target(cut, target)
    assert 6 <= len(partial.ids) < 54
    truth = np.array(views[0].truth["image_points"]["left"])[partial.ids]
    assert np.abs(partial.points - truth).max() < 0.3
    res = run_session(
        shots, target, "pinhole", "stereo", {c.role: (640, 480) for c in cams}, no_progress
    )
    K = res.cameras["left"].calibration.intrinsics.camera_matrix
    assert abs(K[0, 0] / cams[0].intrinsics.camera_matrix[0, 0] - 1) < 3e-3
    assert "left00.png" in res.cameras["left"].calibration.views
    assert abs(res.stereo[("left", "right")].baseline_mm - 120.0) < 0.5


def test_a_pair_one_above_the_other_rectifies_its_columns() -> None:
    """OpenCV rectifies a vertical pair to common columns: its rectification error is
    measured across them (it was the rows' 14 000 px for the sphere cell's c1-c3 pair)."""
    from measurement.calibration.stereo import _rectified_rows, rectify

    cam = calibration_rig(1)[0].intrinsics
    R, t = np.eye(3), np.array([5.0, -120.0, 0.0])  # the second camera 120 mm higher
    grid = np.array(
        [[x, y, 600.0] for x in np.linspace(-80, 80, 9) for y in np.linspace(-60, 60, 7)]
    )
    px1 = project_points(grid, cam)
    px2 = project_points(grid @ R.T + t, cam)
    R1, R2, P1, P2, _ = rectify(cam, cam, R, t)
    cal = SimpleNamespace(intrinsics=cam)
    across = _rectified_rows(
        [View("a", px1, grid)], [View("b", px2, grid)], cal, cal, R1, R2, P1, P2
    )  # type: ignore[arg-type]
    assert np.sqrt(np.mean(across**2)) < 1e-6


def test_a_rig_covariance_symmetric_to_its_rounding_is_kept() -> None:
    """A bundle's covariance is symmetric only to its rounding (tiny entries included): kept,
    made exactly symmetric; one that is not symmetric, or names an unknown parameter, is
    refused."""
    from measurement.camera import RigSolution
    from measurement.errors import InvalidInput

    names = ("c1.fx", "c1.cx", "c2.tx")
    cov = np.diag([1.0, 0.04, 0.01]) + 1e-3
    cov[0, 2] += 1e-3 * 2e-6  # what an inverse leaves
    kept = RigSolution("bundle", 0.0, 0.0, names, cov)
    assert kept.covariance is not None and np.array_equal(kept.covariance, kept.covariance.T)
    cov[0, 2] += 0.05
    with pytest.raises(InvalidInput, match="symmetric"):
        RigSolution("bundle", 0.0, 0.0, names, cov)
    with pytest.raises(InvalidInput, match=r"c1\.bogus"):
        RigSolution("bundle", 0.0, 0.0, ("c1.bogus",), np.eye(1))
