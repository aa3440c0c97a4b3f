"""Guided capture on exact board corners: the tilts it reads without a calibration, and
where it sends the next view."""

import numpy as np

from measurement.calibration.guidance import capture_guide
from measurement.calibration.quality import tilt_deg
from measurement.calibration.target import TargetSpec
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.targets import _project, random_board_pose

TARGET = TargetSpec()
CAM = calibration_rig(1, scale=0.5)[0]
OBJ = TARGET.object_points()


def _views(n: int, seed: int, **pose: object) -> tuple[list[np.ndarray], list[float]]:
    rng = np.random.default_rng(seed)
    poses = [random_board_pose(TARGET, [CAM], rng, **pose) for _ in range(n)]  # type: ignore[arg-type]
    return [_project(CAM, R, t, OBJ)[0] for R, t in poses], [
        tilt_deg(CAM.R_world_cam.T @ R) for R, _ in poses
    ]


def test_tilts_are_read_without_a_calibration() -> None:
    points, truth = _views(8, 0, fill=(0.45, 0.7), tilt_max_deg=45)
    g = capture_guide(points, [OBJ] * 8, (640, 480))
    np.testing.assert_allclose(g.tilts_deg, truth, atol=2.0)
    assert [lean is None for lean in g.leans] == [t <= 15 for t in g.tilts_deg]
    assert not g.done and "10 or more wanted" in g.advice


def test_the_next_view_goes_where_the_image_is_empty() -> None:
    # boards only in the right half of the image
    points, _ = _views(12, 1, fill=(0.3, 0.4), tilt_max_deg=10)
    right = [p for p in points if p[:, 0].min() > 320][:4]
    g = capture_guide(right, [OBJ] * len(right), (640, 480))
    _, _, x1, _ = g.next_box
    assert x1 <= 1 / 3 + 1e-9 and g.next_region in ("upper-left", "lower-left")
    assert "upper-left" in g.advice or "lower-left" in g.advice
    # nothing is tilted: the next view is asked to turn
    assert all(lean is None for lean in g.leans) and "turned" in g.advice


def test_enough_views_tilted_every_way_are_enough() -> None:
    points, _ = _views(40, 2, fill=(0.3, 0.5), tilt_max_deg=50)
    g = capture_guide(points, [OBJ] * 40, (640, 480))
    assert g.coverage >= 0.65 and all(
        g.leans.count(d) >= 2 for d in ("left", "right", "up", "down")
    )
    assert g.done and "enough to calibrate" in g.advice
    assert capture_guide([], [], (640, 480)).views == 0
