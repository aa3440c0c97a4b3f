"""The multi-camera bundle adjustment on exact corners with 0.1 px noise (no rendering):
it lands on the truth within its stated sigma, closer than the pairwise poses, and a view
of another shot is left out with the reason."""

import numpy as np

from measurement.calibration.bundle import BundleAdjustment, bundle_adjust
from measurement.calibration.mono import MonoCalibration, View, calibrate_mono
from measurement.calibration.stereo import calibrate_stereo
from measurement.calibration.target import TargetSpec
from measurement.pose import Pose, rotation_angle_deg
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import _project, random_board_pose

TARGET = TargetSpec()


def _truth(cam: RigCamera) -> Pose:
    """The camera's pose in the first camera's frame (the rig's world frame is c1's)."""
    return Pose(cam.R_world_cam.T, -cam.R_world_cam.T @ cam.t_world_cam)


def _solve(
    seed: int, target: TargetSpec = TARGET, shots: int = 12
) -> tuple[
    list[RigCamera], dict[str, dict[str, View]], dict[str, MonoCalibration], dict[str, Pose]
]:
    cams = calibration_rig(3, scale=0.5)
    rng = np.random.default_rng(seed)
    obj = target.object_points()
    poses = [
        random_board_pose(target, cams, rng, fill=(0.45, 0.7), tilt_max_deg=40)
        for _ in range(shots)
    ]
    views = {
        c.role: {
            f"s{k:02d}": View(
                f"{c.role}_{k:02d}",
                _project(c, R, t, obj)[0] + rng.normal(0, 0.1, (len(obj), 2)),
                obj,
            )
            for k, (R, t) in enumerate(poses)
        }
        for c in cams
    }
    size = (cams[0].intrinsics.width, cams[0].intrinsics.height)
    mono = {r: calibrate_mono(list(v.values()), size, "pinhole") for r, v in views.items()}
    return cams, views, mono


def _pairwise(views: dict[str, dict[str, View]], mono: dict[str, MonoCalibration], b: str) -> Pose:
    keys = sorted(set(views["c1"]) & set(views[b]))
    s = calibrate_stereo([(views["c1"][k], views[b][k]) for k in keys], mono["c1"], mono[b])
    return Pose(s.R, s.t)


def _adjust(
    views: dict[str, dict[str, View]], mono: dict[str, MonoCalibration], **kw: bool
) -> BundleAdjustment:
    start = {b: _pairwise(views, mono, b) for b in ("c2", "c3")}
    return bundle_adjust(["c1", "c2", "c3"], views, mono, start, **kw)


def test_bundle_poses_match_the_truth_within_their_sigma_and_beat_the_pairs() -> None:
    cams, views, mono = _solve(1)
    ba = _adjust(views, mono)
    assert ba.shots == 12 and not ba.rejected
    assert 0.12 < ba.rms < 0.15  # the corners' noise, 0.1 px per coordinate
    for cam in cams[1:]:
        truth, pose, pair = _truth(cam), ba.poses[cam.role], _pairwise(views, mono, cam.role)
        sd = ba.std(cam.role)
        err = pose.t_cam_ref - truth.t
        sigma = np.array([sd["tx"], sd["ty"], sd["tz"]])
        assert np.all(np.abs(err) < 4 * sigma), (err, sigma)
        # the pairwise pose, with each camera's intrinsics held, strays further along the axis
        assert np.linalg.norm(err) < np.linalg.norm(pair.t - truth.t)
        assert rotation_angle_deg(pose.R_cam_ref @ truth.R.T) < 0.2
        # the joint covariance reaches the stored pose in CameraPose's layout
        assert pose.covariance is not None and pose.covariance.shape == (6 + 8 + 8, 6 + 8 + 8)
        np.testing.assert_allclose(np.sqrt(pose.covariance[3, 3]), sd["tx"])
    for cam in cams:
        K, K0 = ba.intrinsics[cam.role].camera_matrix, cam.intrinsics.camera_matrix
        sd = ba.std(cam.role)
        assert abs(K[0, 0] - K0[0, 0]) < 4 * sd["fx"] and abs(K[0, 2] - K0[0, 2]) < 4 * sd["cx"]


def test_a_view_of_another_shot_is_left_out_with_the_reason() -> None:
    _, views, mono = _solve(2)
    # c3's image of shot 3 is really shot 7's: mono still uses it (it is a good view of a
    # board), the pairs and the bundle must not
    views["c3"]["s03"] = View(
        "c3_03", views["c3"]["s07"].image_points, views["c3"]["s07"].object_points
    )
    size = (640, 480)
    mono["c3"] = calibrate_mono(list(views["c3"].values()), size, "pinhole")
    ba = _adjust(views, mono)
    assert [v.name for v in ba.rejected] == ["c3_03"]
    assert ba.rejected[0].reason == "pair_mismatch" and "another shot" in ba.rejected[0].detail
    assert ba.rms < 0.15


def test_centrosymmetric_views_counted_from_the_other_end_are_turned() -> None:
    target = TargetSpec("chessboard", 7, 5, 25.0)
    assert target.centrosymmetric
    _, views, mono = _solve(3, target)
    flipped = views["c2"]["s04"]
    views["c2"]["s04"] = View(
        flipped.name, flipped.image_points[::-1].copy(), flipped.object_points
    )
    mono["c2"] = calibrate_mono(list(views["c2"].values()), (640, 480), "pinhole")
    start = {"c2": _pairwise(views, mono, "c2"), "c3": _pairwise(views, mono, "c3")}
    # as counted, the flipped view does not fit the shot's board pose
    as_counted = bundle_adjust(["c1", "c2", "c3"], views, mono, start)
    assert [v.name for v in as_counted.rejected] == ["c2_04"]
    ba = bundle_adjust(["c1", "c2", "c3"], views, mono, start, board=target.object_points())
    assert ba.reordered == ("c2_04",) and not ba.rejected and ba.rms < 0.15


def test_the_first_cameras_odd_image_is_the_one_left_out() -> None:
    """The shot's board pose comes from the view the others agree with, so a wrong image of
    the reference camera does not cost the other cameras theirs."""
    _, views, mono = _solve(5)
    views["c1"]["s03"] = View(
        "c1_03", views["c1"]["s07"].image_points, views["c1"]["s07"].object_points
    )
    mono["c1"] = calibrate_mono(list(views["c1"].values()), (640, 480), "pinhole")
    ba = _adjust(views, mono)
    assert [v.name for v in ba.rejected] == ["c1_03"]
