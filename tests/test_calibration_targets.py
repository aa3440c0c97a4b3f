"""Several targets in one session (rendered boards): each view is detected and solved with
the target it names, a pair uses only shots whose two images show one target, and targets
that cannot share a session are refused with the reason."""

import numpy as np
import pytest

from measurement.calibration.session import Shot, checked_targets, run_session
from measurement.calibration.target import TargetSpec
from measurement.errors import InvalidInput
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import calibration_views
from tests.test_calibration import NOISE, no_progress

SMALL = TargetSpec("chessboard", 9, 6, 25.0)
LARGE = TargetSpec("chessboard", 7, 6, 40.0)


def test_a_pair_calibrates_from_two_boards() -> None:
    cams = calibration_rig(2, scale=0.5)
    rng = np.random.default_rng(4)
    small = calibration_views(SMALL, cams, 6, NOISE, rng, tilt_max_deg=40, fill=(0.45, 0.7))
    large = calibration_views(LARGE, cams, 6, NOISE, rng, tilt_max_deg=40, fill=(0.45, 0.7))
    shots = {
        c.role: [
            *(
                Shot(f"s{k}", f"{c.role}_s{k}.png", v.frames[c.role], 0)
                for k, v in enumerate(small)
            ),
            *(
                Shot(f"l{k}", f"{c.role}_l{k}.png", v.frames[c.role], 1)
                for k, v in enumerate(large)
            ),
        ]
        for c in cams
    }
    # one shot whose right image shows the other board
    shots["right"][2] = Shot("s2", "right_s2.png", large[0].frames["right"], 1)
    res = run_session(
        shots, [SMALL, LARGE], "pinhole", "stereo", {c.role: (640, 480) for c in cams}, no_progress
    )
    for cam in cams:
        cal = res.cameras[cam.role].calibration
        assert len(cal.views) == 12 and {len(o) for o in cal.object_points} == {54, 42}
        K, K0 = cal.intrinsics.camera_matrix, cam.intrinsics.camera_matrix
        assert abs(K[0, 0] - K0[0, 0]) < 4 * cal.std["fx"]
    pair = res.stereo[("left", "right")]
    assert len(pair.pair_rms) == 11 and abs(pair.baseline_mm - 120.0) < 0.5
    assert any(
        a.startswith("left_s2.png+right_s2.png: the two images show different targets")
        for a in res.advice
    )


def test_targets_that_cannot_share_a_session_are_refused() -> None:
    assert checked_targets([SMALL, LARGE]) == (SMALL, LARGE)
    with pytest.raises(InvalidInput, match="half a turn"):
        checked_targets([SMALL, TargetSpec("chessboard", 7, 5, 25.0)])
    with pytest.raises(InvalidInput, match="same marker ids"):
        checked_targets([TargetSpec("charuco", 8, 6, 20.0), TargetSpec("charuco", 10, 7, 15.0)])
    with pytest.raises(InvalidInput, match="circle grids share a session only"):
        checked_targets([TargetSpec("asymmetric_circles", 4, 11, 20.0, dot_radius_mm=5.0), SMALL])
    with pytest.raises(InvalidInput, match="no target 2"):
        run_session(
            {"c1": [Shot("a", "a.png", np.zeros((480, 640), np.uint8), 2)]},
            [SMALL, LARGE],
            "pinhole",
            "mono",
            {"c1": (640, 480)},
            no_progress,
        )
