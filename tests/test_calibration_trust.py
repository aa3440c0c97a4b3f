"""Calibration must not fail silently (issue 15): a centrosymmetric board counted from
opposite ends in a pair, a false detection in a larger board, a wrong pattern size."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from measurement.calibration import session
from measurement.calibration.cross_check import CORE, FISHEYE_PARAMS
from measurement.calibration.detect import TargetRejected, detect_target
from measurement.calibration.mono import View, calibrate_mono
from measurement.calibration.projection_uncertainty import projection_sigma
from measurement.calibration.quality import _percent, assess
from measurement.calibration.reference import reference_plane
from measurement.calibration.session import run_session
from measurement.calibration.target import TargetSpec
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.cells import hole_plate
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import _project, calibration_views, random_board_pose
from tests.test_calibration import REAL, no_progress, shots_by_role

NOISE = SensorModel(noise_sigma_dn=2.0)
ODD = TargetSpec(cols=7, rows=5, pitch_mm=30.0)  # odd x odd corners: the same turned 180 deg


@pytest.fixture(scope="module")
def odd_pair() -> tuple[list, list]:
    cams = calibration_rig(2, scale=0.5)
    return cams, calibration_views(ODD, cams, 8, NOISE, np.random.default_rng(5), fill=(0.4, 0.6))


def test_a_pair_counted_from_opposite_ends_is_recounted(
    odd_pair: tuple[list, list], monkeypatch: pytest.MonkeyPatch
) -> None:
    cams, views = odd_pair
    shots = shots_by_role(cams, views)
    flipped = shots["right"][3].pixels
    detect = session.detect_target

    def counted_from_the_other_end(pixels: np.ndarray, target: TargetSpec):  # type: ignore[no-untyped-def]
        found = detect(pixels, target)
        return replace(found, points=found.points[::-1].copy()) if pixels is flipped else found

    monkeypatch.setattr(session, "detect_target", counted_from_the_other_end)
    size = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in cams}
    res = run_session(shots, ODD, "pinhole", "stereo", size, no_progress)
    pair = res.stereo[("left", "right")]
    assert pair.reordered == ("left03.png+right03.png",)
    assert abs(pair.baseline_mm / 120.0 - 1) < 2e-3, pair.baseline_mm
    assert pair.row_error_rms < 0.2 and pair.rejected == ()


def test_pairs_of_different_board_poses_are_left_out(odd_pair: tuple[list, list]) -> None:
    cams, views = odd_pair
    shots = shots_by_role(cams, views)
    right = shots["right"]
    right[5], right[6] = (
        replace(right[5], pixels=right[6].pixels),
        replace(right[6], pixels=right[5].pixels),
    )
    size = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in cams}
    pair = run_session(shots, ODD, "pinhole", "stereo", size, no_progress).stereo[("left", "right")]
    assert {r.name for r in pair.rejected} == {"left05.png+right05.png", "left06.png+right06.png"}
    assert all(r.reason == "pair_mismatch" for r in pair.rejected)
    assert abs(pair.baseline_mm / 120.0 - 1) < 2e-3


def test_a_view_without_its_partner_is_reported(odd_pair: tuple[list, list]) -> None:
    cams, views = odd_pair
    shots = shots_by_role(cams, views)
    del shots["right"][7]
    size = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in cams}
    res = run_session(shots, ODD, "pinhole", "stereo", size, no_progress)
    assert res.unpaired[("left", "right")] == ("left07.png",)
    assert any(a.startswith("left07.png: no image of the other camera") for a in res.advice)
    assert "left07.png" in res.cameras["left"].calibration.views  # it calibrates left alone


@pytest.fixture(scope="module")
def board_views() -> list:
    """Four rendered views of the 9 x 6 board, half scale."""
    cams = calibration_rig(1, scale=0.5)
    return calibration_views(
        TargetSpec(), cams, 4, NOISE, np.random.default_rng(3), fill=(0.5, 0.8)
    )


def test_a_grid_of_every_other_corner_is_not_taken_for_the_board(board_views: list) -> None:
    frame = board_views[1].frames["c1"]
    assert detect_target(frame, TargetSpec()).points.shape == (54, 2)
    # declared 5 x 4, OpenCV's sector detector finds a grid there: every other corner
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    ok, corners = cv2.findChessboardCornersSB(frame, (5, 4), flags=flags)
    spacing = np.median(np.linalg.norm(np.diff(corners.reshape(4, 5, 2), axis=1), axis=2))
    true = np.asarray(board_views[1].truth["image_points"]["c1"]).reshape(6, 9, 2)
    assert ok and spacing > 1.8 * np.median(np.linalg.norm(np.diff(true, axis=1), axis=2))
    with pytest.raises(TargetRejected, match="alternating colour") as err:
        detect_target(frame, TargetSpec(cols=5, rows=4))
    assert err.value.reason == "not_found"


def test_a_block_of_a_larger_board_is_refused(board_views: list) -> None:
    """Only 7 x 5 of the board's 9 x 6 corners in view; 6 x 4 declared."""
    frame = board_views[0].frames["c1"]
    corners = np.asarray(board_views[0].truth["image_points"]["c1"]).reshape(6, 9, 2)
    x0, y0 = np.maximum(corners[:, 0, 0].min() - 40, 0), np.maximum(corners[0, :, 1].min() - 40, 0)
    x1, y1 = corners[:, 6, 0].max() + 5, corners[4, :, 1].max() + 5
    part = np.ascontiguousarray(frame[int(y0) : int(y1), int(x0) : int(x1)])
    with pytest.raises(TargetRejected, match="more corners than declared") as err:
        detect_target(part, TargetSpec(cols=6, rows=4))
    assert err.value.reason == "larger_pattern"


def test_stated_sigmas_are_those_leaving_one_view_out_supports() -> None:
    """OpenCV's left views: their corners err together along each view's edges, so the
    formal sigmas understate how far the result moves when one view is left out (about
    2.7 times here); the sigmas stated are the larger, and the verdict says why."""
    target = TargetSpec()
    views = [
        View(f.name, detect_target(cv2.imread(str(f), cv2.IMREAD_UNCHANGED), target).points,
             target.object_points())
        for f in sorted(REAL.glob("left*.jpg"))
    ]  # fmt: skip
    cal = calibrate_mono(views, (640, 480), "pinhole")
    check = cal.jackknife
    assert check is not None and check.views == len(cal.views) and check.ratio > 1.5
    for name in CORE:  # stated: the larger of the formal sigma and the scatter
        assert cal.std[name] >= check.formal_std[name]
        assert 0.67 < cal.std[name] / check.std[name] < 1.5, name
    quality = assess(cal, (640, 480), list(cal.points))
    assert quality.verdict != "good" and "leaving one view out" in quality.rule
    assert any("disagree" in a for a in quality.advice)


def test_the_check_leaves_a_right_formal_sigma_alone() -> None:
    """Exact corners with independent noise: the formal sigma is right, and leaving one view
    out agrees with it, within chance, in all but a few of 20 calibrations of 12 views."""
    cams = hole_plate.rig(0.25)
    target = hole_plate.CALIBRATION_BOARD
    obj = target.object_points()
    rng = np.random.default_rng(4)
    poses = [random_board_pose(target, list(cams), rng) for _ in range(12)]
    clean = [_project(cams[0], R, t, obj)[0] for R, t in poses]
    size = (cams[0].intrinsics.width, cams[0].intrinsics.height)
    checks = []
    for _ in range(20):
        views = [View(f"v{k}", c + rng.normal(0, 0.1, c.shape), obj) for k, c in enumerate(clean)]
        checks.append(calibrate_mono(views, size, "pinhole_k3", reject_outliers=False).jackknife)
    ratios = [c.ratio for c in checks if c is not None and c.ratio is not None]
    assert len(ratios) == 20 and 0.8 < np.median(ratios) < 1.3
    assert sum(c.disagrees for c in checks if c is not None) <= 2


def _corners_of(camera: object, n_views: int, seed: int) -> list[View]:
    """Exact corners of the 9 x 6 board through ``camera``, with 0.1 px noise."""
    target = TargetSpec()
    rng = np.random.default_rng(seed)
    obj = target.object_points()
    views = []
    for k in range(n_views):
        R, t = random_board_pose(target, [camera], rng, fill=(0.6, 0.95), tilt_max_deg=45)
        px = _project(camera, R, t, obj)[0]
        views.append(View(f"v{k}", px + rng.normal(0, 0.1, px.shape), obj))
    return views


def test_a_model_short_of_the_lens_is_named() -> None:
    """A wide lens (f 450 px at 640 x 480) with k3, calibrated without it from boards that
    fill the view: the pinhole_k3 fit is significantly better and the report says to use
    it; with k3 the next richer model adds nothing. (A k3 the views' field cannot show
    leaves no trace in the residuals: no test on them finds it.)"""
    cam = calibration_rig(1, scale=0.5)[0]
    K = cam.intrinsics.camera_matrix.copy()
    K[0, 0] = K[1, 1] = 450.0
    d = np.array([-0.3, 0.1, 0.0, 0.0, -0.08])
    lens = replace(cam, intrinsics=replace(cam.intrinsics, camera_matrix=K, dist_coeffs=d))
    views = _corners_of(lens, 16, 3)
    short = calibrate_mono(views, (640, 480), "pinhole")
    assert short.model_check is not None and short.model_check.richer == "pinhole_k3"
    assert short.model_check.richer_fits_better
    quality = assess(short, (640, 480), list(short.points))
    # the views disagree too (leaving one out moves the result beyond chance): poor
    assert quality.verdict == "poor" and short.jackknife is not None and short.jackknife.disagrees
    assert any("pinhole_k3 model" in a for a in quality.advice)
    right = calibrate_mono(views, (640, 480), "pinhole_k3")
    assert right.model_check is not None and not right.model_check.richer_fits_better


def test_degenerate_rational_coefficients_are_named(board_views: list) -> None:
    """A plain lens fitted with the rational model from four views: numerator and
    denominator cancel (coefficients in the hundreds), and the report says so."""
    target = TargetSpec()
    views = [
        View(f"v{k}", detect_target(v.frames["c1"], target).points, target.object_points())
        for k, v in enumerate(board_views)
    ]
    cal = calibrate_mono(views, (640, 480), "rational")
    check = cal.model_check
    assert check is not None and check.degenerate is not None and check.degenerate > 10
    quality = assess(cal, (640, 480), list(cal.points))
    assert quality.verdict == "poor"  # four views; the coefficients alone would make it usable
    assert any("numerator and" in a for a in quality.advice)


def test_a_fisheye_camera_with_its_jackknife_covariance_finds_a_reference_plane() -> None:
    """Fisheye calibrations now carry a covariance; the plane's (a pinhole Jacobian) is not
    computed for them, where it used to index past the fisheye's coefficients."""
    cam = calibration_rig(1, scale=0.5, fisheye=True)[0]
    intr = replace(cam.intrinsics, covariance=np.eye(8) * 1e-4, covariance_params=FISHEYE_PARAMS)
    target = TargetSpec()
    R, t = random_board_pose(target, [cam], np.random.default_rng(2))
    px = _project(cam, R, t, target.object_points())[0]
    plane, rms = reference_plane(View("ref", px, target.object_points()), intr, 0.0)
    assert rms < 1e-3 and plane.covariance is None


def test_the_projection_uncertainty_map_grows_where_the_views_did_not_reach() -> None:
    """OpenCV's left views cover the middle of the image: a ray there is uncertain by about
    0.25 px (1 sigma, pinhole_k3), towards the corners by over 10 px, and the advice says so.
    Four times the covariance is twice the sigma."""
    target = TargetSpec()
    views = [
        View(f.name, detect_target(cv2.imread(str(f), 0), target).points, target.object_points())
        for f in sorted(REAL.glob("left*.jpg"))
    ]
    cal = calibrate_mono(views, (640, 480), "pinhole_k3")
    x, y, sigma = projection_sigma(cal.intrinsics)
    assert sigma.shape == (len(y), len(x))
    middle = sigma[len(y) // 2, len(x) // 2]
    assert 0.1 < middle < 1.0 and sigma[0, 0] > 10 * middle
    quality = assess(cal, (640, 480), list(cal.points))
    assert quality.projection_sigma is not None
    assert any("extrapolates" in a for a in quality.advice)
    doubled = replace(cal.intrinsics, covariance=4 * cal.intrinsics.covariance)
    assert np.allclose(projection_sigma(doubled)[2], 2 * sigma, rtol=1e-3)  # to first order


def test_too_few_views_are_advised_and_a_near_miss_reads_as_a_miss(board_views: list) -> None:
    target = TargetSpec()
    views = [
        View(f"v{k}", detect_target(v.frames["c1"], target).points, target.object_points())
        for k, v in enumerate(board_views)
    ]
    quality = assess(calibrate_mono(views, (640, 480), "pinhole"), (640, 480), [])
    assert quality.rule.startswith("only 4 usable views")
    assert any(a.startswith("add views: 4 were usable") for a in quality.advice)
    assert _percent(0.646) == "64.6 %" and _percent(0.65) == "65 %" and _percent(0.57) == "57 %"


def test_two_cameras_mixed_in_one_session_are_rated_poor() -> None:
    """OpenCV's left and right images calibrated as one camera: the views disagree beyond
    what their residuals say (leaving one out moves the result over 4 times its formal
    sigma against 2.5 for the left images alone), so the set is rated poor. (Two cameras
    whose focal lengths differ by a percent or so can hide in the views' distances: each
    view's pose takes the difference up.)"""
    target = TargetSpec()
    views = {
        side: [
            View(
                p.name, detect_target(cv2.imread(str(p), 0), target).points, target.object_points()
            )
            for p in sorted(REAL.glob(f"{side}*.jpg"))
        ]
        for side in ("left", "right")
    }
    alone = calibrate_mono(views["left"], (640, 480), "pinhole_k3")
    mixed = calibrate_mono(views["left"] + views["right"], (640, 480), "pinhole_k3")
    assert assess(alone, (640, 480), list(alone.points)).verdict == "usable"
    quality = assess(mixed, (640, 480), list(mixed.points))
    assert quality.verdict == "poor" and "leaving one view out moves" in quality.rule
    assert mixed.jackknife is not None and alone.jackknife is not None
    assert mixed.jackknife.ratio > 1.5 * (alone.jackknife.ratio or 0)
