"""What an engineer may hold instead of estimating (exact corners, 0.1 px noise): the
principal point, the aspect ratio, distortion terms; and how few views that needs."""

import numpy as np
import pytest

from measurement.calibration.bundle import bundle_adjust
from measurement.calibration.mono import FitOptions, View, calibrate_mono
from measurement.calibration.stereo import calibrate_stereo
from measurement.calibration.target import TargetSpec
from measurement.errors import DegenerateFit, InvalidInput
from measurement.pose import Pose
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import _project, random_board_pose

TARGET = TargetSpec()
OBJ = TARGET.object_points()
SIZE = (640, 480)


def _views(cams, n: int, seed: int) -> dict[str, list[View]]:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    poses = [
        random_board_pose(TARGET, cams, rng, fill=(0.45, 0.7), tilt_max_deg=40) for _ in range(n)
    ]
    return {
        c.role: [
            View(
                f"{c.role}_{k}", _project(c, R, t, OBJ)[0] + rng.normal(0, 0.1, (len(OBJ), 2)), OBJ
            )
            for k, (R, t) in enumerate(poses)
        ]
        for c in cams
    }


def test_held_parameters_stay_held_and_leave_the_covariance() -> None:
    cam = calibration_rig(1, scale=0.5)[0]
    views = _views([cam], 10, 1)["c1"]
    held = FitOptions(fix_principal_point=True, fix_aspect_ratio=True, zero=("k3", "tangential"))
    cal = calibrate_mono(views, SIZE, "pinhole_k3", options=held)
    K, d = cal.intrinsics.camera_matrix, cal.intrinsics.dist_coeffs
    assert K[0, 0] == pytest.approx(K[1, 1], abs=1e-9)  # square pixels
    assert (K[0, 2], K[1, 2]) == pytest.approx((319.5, 239.5), abs=0.51)  # OpenCV's centre
    assert d[2] == d[3] == d[4] == 0.0
    names = cal.intrinsics.covariance_params
    assert names == ("fx", "fy", "k1", "k2")
    C = cal.intrinsics.covariance
    assert C is not None
    # fy follows fx: wholly correlated, the same sigma with square pixels
    assert C[0, 1] == pytest.approx(np.sqrt(C[0, 0] * C[1, 1]), rel=1e-9)
    free = calibrate_mono(views, SIZE, "pinhole_k3")
    assert free.intrinsics.covariance_params[:4] == ("fx", "fy", "cx", "cy")
    assert cal.options == held and free.options == FitOptions()


def test_fewer_views_do_when_less_is_estimated() -> None:
    cam = calibration_rig(1, scale=0.5)[0]
    views = _views([cam], 2, 2)["c1"]
    assert FitOptions().min_views == 2 and FitOptions(fix_principal_point=True).min_views == 1
    with pytest.raises(DegenerateFit, match=r"only 1 usable views \(at least 2 needed"):
        calibrate_mono(views[:1], SIZE, "pinhole")
    cal = calibrate_mono(views[:1], SIZE, "pinhole", options=FitOptions(fix_principal_point=True))
    f0 = cam.intrinsics.camera_matrix[0, 0]
    assert abs(cal.intrinsics.camera_matrix[0, 0] / f0 - 1) < 0.02


def test_options_a_model_cannot_hold_are_refused() -> None:
    views = _views(calibration_rig(1, scale=0.5), 4, 3)["c1"]
    with pytest.raises(InvalidInput, match="no term k5"):
        calibrate_mono(views, SIZE, "pinhole_k3", options=FitOptions(zero=("k5",)))
    with pytest.raises(InvalidInput, match="aspect ratio"):
        calibrate_mono(views, SIZE, "fisheye", options=FitOptions(fix_aspect_ratio=True))


def test_the_bundle_keeps_a_held_aspect_ratio() -> None:
    cams = calibration_rig(3, scale=0.5)
    views = _views(cams, 10, 4)
    square = FitOptions(fix_aspect_ratio=True)
    mono = {r: calibrate_mono(v, SIZE, "pinhole", options=square) for r, v in views.items()}
    start = {}
    for b in ("c2", "c3"):
        s = calibrate_stereo(list(zip(views["c1"], views[b], strict=True)), mono["c1"], mono[b])
        start[b] = Pose(s.R, s.t)
    keyed = {r: {v.name[-1]: v for v in vs} for r, vs in views.items()}
    ba = bundle_adjust(["c1", "c2", "c3"], keyed, mono, start)
    for r in ("c1", "c2", "c3"):
        K = ba.intrinsics[r].camera_matrix
        assert K[0, 0] == pytest.approx(K[1, 1], rel=1e-12)
        assert ba.std(r)["fy"] == pytest.approx(ba.std(r)["fx"], rel=1e-9)
    assert 0.12 < ba.rms < 0.15
