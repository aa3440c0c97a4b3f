"""A misplaced corner is left out alone, not with its view (exact corners, 0.1 px noise):
for one camera, for a pair (the pair uses the points both views kept) and for a board that
a camera counted from the other end."""

import numpy as np

from measurement.calibration.mono import View, calibrate_mono
from measurement.calibration.quality import assess
from measurement.calibration.stereo import calibrate_stereo
from measurement.calibration.target import TargetSpec
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import _project, random_board_pose

SIZE = (640, 480)


def _views(target: TargetSpec, cams, n: int, seed: int) -> dict[str, list[View]]:  # type: ignore[no-untyped-def]
    obj = target.object_points()
    rng = np.random.default_rng(seed)
    poses = [
        random_board_pose(target, cams, rng, fill=(0.45, 0.7), tilt_max_deg=40) for _ in range(n)
    ]
    return {
        c.role: [
            View(
                f"{c.role}{k:02d}",
                _project(c, R, t, obj)[0] + rng.normal(0, 0.1, (len(obj), 2)),
                obj,
            )
            for k, (R, t) in enumerate(poses)
        ]
        for c in cams
    }


def _misplace(view: View, ids: list[int], by_px: float) -> View:
    pts = view.image_points.copy()
    pts[ids] += by_px
    return View(view.name, pts, view.object_points, view.ids)


def test_misplaced_corners_leave_their_view_in() -> None:
    cam = calibration_rig(1, scale=0.5)[0]
    views = _views(TargetSpec(), [cam], 10, 1)["c1"]
    views[3] = _misplace(views[3], [0, 17, 40], 4.0)
    cal = calibrate_mono(views, SIZE, "pinhole")
    assert "c100" not in [r.name for r in cal.rejected] and len(cal.views) == 10
    assert cal.corner_outliers == {"c103": (0, 17, 40)}
    k = cal.views.index("c103")
    assert len(cal.points[k]) == 51 and list(cal.ids[k][:3]) == [1, 2, 3]
    assert cal.rms < 0.15
    K, K0 = cal.intrinsics.camera_matrix, cam.intrinsics.camera_matrix
    assert abs(K[0, 0] - K0[0, 0]) < 4 * cal.std["fx"]
    quality = assess(cal, SIZE, list(cal.points))
    assert any("3 corners of 1 views were left out" in a for a in quality.advice)


def test_a_pair_uses_the_corners_both_views_kept() -> None:
    cams = calibration_rig(2, scale=0.5)
    views = _views(TargetSpec(), cams, 8, 2)
    views["left"][2] = _misplace(views["left"][2], [5], 5.0)
    views["right"][4] = _misplace(views["right"][4], [9, 10], -5.0)
    cal = {r: calibrate_mono(v, SIZE, "pinhole") for r, v in views.items()}
    assert cal["left"].corner_outliers == {"left02": (5,)}
    pairs = list(zip(cal["left"].solved_views(), cal["right"].solved_views(), strict=True))
    s = calibrate_stereo(pairs, cal["left"], cal["right"])
    assert not s.rejected and abs(s.baseline_mm - 120.0) < 0.5 and s.row_error_rms < 0.2


def test_a_board_counted_from_the_other_end_keeps_its_corners_apart() -> None:
    """7 x 5 corners look alike turned by half a turn: the right camera counted one shot from
    the other end, and one of its corners was misplaced; the pair is re-counted by ids."""
    target = TargetSpec("chessboard", 7, 5, 25.0)
    cams = calibration_rig(2, scale=0.5)
    views = _views(target, cams, 8, 3)
    turned = views["right"][3]
    turned = View(turned.name, turned.image_points[::-1].copy(), turned.object_points)
    views["right"][3] = _misplace(turned, [2], 5.0)
    cal = {r: calibrate_mono(v, SIZE, "pinhole") for r, v in views.items()}
    assert cal["right"].corner_outliers == {"right03": (2,)}
    s = calibrate_stereo(
        list(zip(cal["left"].solved_views(), cal["right"].solved_views(), strict=True)),
        cal["left"],
        cal["right"],
        target.object_points(),
    )
    assert s.reordered == ("left03+right03",) and not s.rejected
    assert abs(s.baseline_mm - 120.0) < 0.5 and s.row_error_rms < 0.2
