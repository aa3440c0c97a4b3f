"""Calibration against exact synthetic truth and against OpenCV's reference on real images."""

import glob
from pathlib import Path

import cv2
import numpy as np
import pytest

from measurement.calibration.detect import TargetRejected, detect_target
from measurement.calibration.mono import View, calibrate_mono
from measurement.calibration.session import SessionResult, Shot, run_session
from measurement.calibration.stereo import calibrate_stereo
from measurement.calibration.target import TargetSpec
from measurement.errors import DegenerateFit
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.cells import gauging
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import calibration_views

NOISE = SensorModel(noise_sigma_dn=2.0)
TARGET = TargetSpec()
# OpenCV's sample images ship with the suite (tests/data/, with their source and licence)
REAL = Path(__file__).resolve().parent / "data" / "opencv-stereo-chessboard"


@pytest.fixture(autouse=True)
def _real_data_present(request: pytest.FixtureRequest) -> None:
    if "real" in request.node.name or "pattern_size" in request.node.name:
        assert (REAL / "left01.jpg").is_file(), f"OpenCV's sample images not found in {REAL}"


SIZE = (1280, 960)


def no_progress(fraction: float, stage: str) -> None:
    pass


def shots_by_role(cams: list, views: list, sep: str = "") -> dict[str, list[Shot]]:
    """Each camera's rendered views as session shots named <role><sep><k>.png."""
    return {
        c.role: [
            Shot(f"{k:02d}", f"{c.role}{sep}{k:02d}.png", v.frames[c.role])
            for k, v in enumerate(views)
        ]
        for c in cams
    }


@pytest.fixture(scope="module")
def stereo_views() -> tuple[list, list]:
    cams = calibration_rig(2)
    views = calibration_views(
        TARGET, cams, 16, NOISE, np.random.default_rng(11), tilt_max_deg=50, fill=(0.45, 0.75)
    )
    return cams, views


@pytest.fixture(scope="module")
def stereo_result(stereo_views) -> SessionResult:  # type: ignore[no-untyped-def]
    cams, views = stereo_views
    shots = shots_by_role(cams, views)
    return run_session(
        shots, TARGET, "pinhole", "stereo", {c.role: SIZE for c in cams}, no_progress
    )


def test_mono_intrinsics_match_the_truth_within_their_stated_uncertainty(
    stereo_views,
    stereo_result,  # type: ignore[no-untyped-def]
) -> None:
    cams, _ = stereo_views
    for cam in cams:
        cal = stereo_result.cameras[cam.role].calibration
        K, K0 = cal.intrinsics.camera_matrix, cam.intrinsics.camera_matrix
        assert abs(K[0, 0] / K0[0, 0] - 1) < 5e-4
        for name, (i, j) in {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}.items():
            err = K[i, j] - K0[i, j]
            assert abs(err) < 3.5 * cal.std[name], (name, err, cal.std[name])
        assert cal.std["cx"] < 1.0 and cal.rms < 0.08 and cal.rejected == ()
        # rendered corners err independently: leaving one view out moves the result about
        # as far as the formal sigma says (the real views in test_calibration_trust do not)
        assert cal.jackknife is not None and 0.6 < cal.jackknife.ratio < 1.6
        assert stereo_result.cameras[cam.role].quality.verdict != "poor"


def test_stereo_baseline_and_rectification(stereo_result: SessionResult) -> None:
    s = stereo_result.stereo[("left", "right")]
    assert abs(s.baseline_mm / 120.0 - 1) < 2e-4
    assert s.row_error_rms < 0.1
    assert s.rejected == ()
    assert "rectified row error" in stereo_result.rule


def test_mixed_up_pair_is_named(stereo_views, stereo_result) -> None:  # type: ignore[no-untyped-def]
    _, views = stereo_views
    left = [
        View(f"left{k:02d}", detect_target(v.frames["left"], TARGET).points, TARGET.object_points())
        for k, v in enumerate(views[:8])
    ]
    right = [
        View(
            f"right{k:02d}", detect_target(v.frames["right"], TARGET).points, TARGET.object_points()
        )
        for k, v in enumerate(views[:8])
    ]
    right[2], right[5] = right[5], right[2]
    cal_l = stereo_result.cameras["left"].calibration
    cal_r = stereo_result.cameras["right"].calibration
    s = calibrate_stereo(list(zip(left, right, strict=True)), cal_l, cal_r)
    named = {r.name for r in s.rejected}
    assert {"left02+right05", "left05+right02"} <= named
    assert all(r.reason == "pair_mismatch" and "pairing" in r.detail for r in s.rejected)


def test_unusable_views_are_rejected_with_the_reason() -> None:
    cam = calibration_rig(1, scale=0.5)[0]
    views = calibration_views(TARGET, [cam], 7, NOISE, np.random.default_rng(2))
    shots = [Shot(f"{k}", f"v{k}.png", v.frames["c1"]) for k, v in enumerate(views)]
    shots.append(Shot("blank", "blank.png", np.full((480, 640), 128, np.uint8)))
    shots.append(Shot("blur", "blurred.png", cv2.GaussianBlur(views[0].frames["c1"], (0, 0), 3)))
    res = run_session({"c1": shots}, TARGET, "pinhole", "mono", {"c1": (640, 480)}, no_progress)
    quality = res.cameras["c1"].quality
    reasons = {r[0]: r[1] for r in quality.rejected}
    assert reasons["blank.png"] == "not_found" and reasons["blurred.png"] == "blurred"
    assert len(res.cameras["c1"].calibration.views) == 7
    # seven untilted-enough views are not a good calibration, and the report says why
    assert quality.verdict in ("usable", "poor") and quality.rule
    assert any("blurred.png" in a for a in quality.advice)


def test_wrong_pattern_size_is_explained() -> None:
    img = cv2.imread(str(REAL / "left01.jpg"), cv2.IMREAD_UNCHANGED)
    with pytest.raises(TargetRejected, match="no chessboard of 8 x 6 found"):
        detect_target(img, TargetSpec(cols=8, rows=6))
    with pytest.raises(DegenerateFit, match="only 0 usable views"):
        calibrate_mono([], (640, 480))


def test_real_left_camera_agrees_with_opencvs_reference() -> None:
    """On the reference's own 13 views our detections agree with OpenCV's solution within
    the stated uncertainty and fit the camera model better (edge-line corners: lower RMS
    than the reference's cornerSubPix corners). The reference itself lists left02's error at
    1.18 px against about 0.19 px for the others: two of its corners are misplaced, and the
    outlier rejection leaves out those two, not the view (which used to lose its 52 good
    corners with them)."""
    files = sorted(glob.glob(str(REAL / "left*.jpg")))
    views = [
        View(
            Path(f).name,
            detect_target(cv2.imread(f, cv2.IMREAD_UNCHANGED), TARGET).points,
            TARGET.object_points(),
        )
        for f in files
    ]
    cal = calibrate_mono(views, (640, 480), "pinhole_k3", reject_outliers=False)
    K = cal.intrinsics.camera_matrix
    reference = (535.916, 535.916, 342.283, 235.571)  # left_intrinsics.yml
    std = [cal.std[n] for n in ("fx", "fy", "cx", "cy")]
    deviation = np.abs(np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]]) - reference)
    assert np.all(deviation < 3 * np.array(std)), (deviation, std)
    assert 0.5 < cal.rms / 0.3926 < 0.9
    cleaned = calibrate_mono(views, (640, 480), "pinhole_k3")
    assert not cleaned.rejected and cleaned.corner_outliers == {"left02.jpg": (18, 45)}
    assert cleaned.rms < 0.7 * cal.rms and cleaned.std["fx"] < 0.5 * cal.std["fx"]


def test_real_stereo_pair_rectifies() -> None:
    shots = {}
    for side in ("left", "right"):
        files = sorted(glob.glob(str(REAL / f"{side}*.jpg")))
        shots[side] = [
            Shot(Path(f).stem[-2:], Path(f).name, cv2.imread(f, cv2.IMREAD_UNCHANGED))
            for f in files
        ]
    res = run_session(
        shots,
        TARGET,
        "pinhole_k3",
        "stereo",
        {"left": (640, 480), "right": (640, 480)},
        no_progress,
    )
    s = res.stereo[("left", "right")]
    assert 80 < s.baseline_mm < 87  # about 83.6 mm for 25 mm squares
    assert s.row_error_rms < 0.5
    # 13 views of a chessboard pin the principal point to about 1 px: the advice says how
    # to do better
    assert any(a.startswith("left: the principal point is known to") for a in res.advice)


def test_reference_plane_with_target_thickness() -> None:
    """The gauging cell's target (2 mm thick) lies on the backlight: the found measuring plane
    is the backlight's surface, Z = 0, not the target's top."""
    cam = gauging.camera(scale=0.5, psf_sigma_px=0.8)
    ref = gauging.reference_plane_capture(cam, NOISE, np.random.default_rng(1), thickness_mm=2)
    from measurement.calibration.reference import reference_plane

    det = detect_target(ref.frames["c1"], gauging.CALIBRATION_TARGET)
    plane, rms = reference_plane(
        View("ref", det.points, gauging.CALIBRATION_TARGET.object_points()), cam.intrinsics, 2.0
    )
    normal = plane.R_cam_plane[:, 2]
    d = -normal @ plane.t_cam_plane
    backlight = cam.world_to_cam(np.array([[30.0, -20.0, 0.0], [-40.0, 35.0, 0.0]]))
    # PnP depth noise ~ Z^2 / (f L) x corner noise = 800^2 / (3300 x 110) x 0.03 ~ 0.05 mm
    assert np.abs(backlight @ normal + d).max() < 0.15  # mm
    assert rms < 0.2


def test_board_symmetry() -> None:
    """Turned by 180 degrees, a board of (cols + 1) x (rows + 1) squares keeps its colours
    exactly when cols + rows is even: then colour cannot fix the corner order."""
    assert not TargetSpec(cols=9, rows=6).centrosymmetric
    assert TargetSpec(cols=8, rows=6).centrosymmetric
    assert TargetSpec(cols=9, rows=7).centrosymmetric
    assert not TargetSpec("charuco", 8, 6, 20.0).centrosymmetric
