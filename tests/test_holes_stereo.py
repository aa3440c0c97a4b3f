"""Hole geometry against exact synthetic truth: the perspective offset of circle centres,
epipolar matching of holes that share an epipolar line, covariance-weighted triangulation,
the neighbour pairs of a layout, and calibrations that carry camera poses."""

import numpy as np
import pytest

from app.services.calibration_codec import from_measurement, to_measurement
from measurement.camera import Calibration, CameraIntrinsics, CameraPose
from measurement.errors import InvalidInput
from measurement.fitting import fit_ellipse
from measurement.geometry import triangulate
from measurement.holes.report import neighbour_pairs
from measurement.holes.scene import StationCamera, hole_scene
from measurement.holes.stereo import StereoPair, circle_centre_offset, match_holes
from measurement.holes.stitch import Layout
from measurement.synthetic.cells import hole_plate

K = np.array([[3200.0, 0, 2000], [0, 3200.0, 1500], [0, 0, 1]])
CAM = CameraIntrinsics(K, np.zeros(5), 4000, 3000)


def _turned(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _pair() -> StereoPair:
    """Two cameras 100 mm apart along x, each turned 10 degrees towards the other."""
    R2 = _turned(-20.0)
    return StereoPair.of((CAM, np.eye(3), np.zeros(3)), (CAM, R2, -R2 @ [100.0, 0, 0]))


def _circle_image(camera, centre, normal, radius, n=720) -> np.ndarray:
    cam, R, t = camera
    u = np.cross(normal, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    s = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = centre + radius * (np.cos(s)[:, None] * u + np.sin(s)[:, None] * v)
    p = (pts @ R.T + t) @ cam.camera_matrix.T
    return p[:, :2] / p[:, 2:]


def test_circle_centre_offset_is_the_ellipse_centre_minus_the_projected_centre() -> None:
    pair = _pair()
    normal = np.array([0.1, -0.05, -1.0])
    normal /= np.linalg.norm(normal)
    centre = np.array([60.0, 30.0, 215.0])
    for camera in pair.cameras:
        ellipse = fit_ellipse(_circle_image(camera, centre, normal, 5.0))
        _, R, t = camera
        p = K @ (R @ centre + t)
        expected = ellipse.centre - p[:2] / p[2]
        got = circle_centre_offset(camera, centre[None], normal, np.array([5.0]))[0]
        assert np.linalg.norm(expected) > 0.1  # the bias is real at this tilt and size
        np.testing.assert_allclose(got, expected, atol=1e-6)


class _View:
    def __init__(self, ellipse):
        self.ellipse = ellipse
        self.rim_ideal = np.zeros((0, 2))


def test_holes_on_one_epipolar_line_match_by_depth_and_size_not_order() -> None:
    pair = _pair()
    normal = np.array([0.0, 0.0, -1.0])
    # a row along the baseline: every hole on (nearly) the same epipolar line
    centres = np.array([[x, 20.0, 215.0] for x in (-80.0, -15.0, 50.0, 115.0, 180.0)])
    rng = np.random.default_rng(1)
    views = [
        [
            _View(fit_ellipse(_circle_image(cam, c, normal, 5.0) + rng.normal(0, 0.02, (720, 2))))
            for c in centres
        ]
        for cam in pair.cameras
    ]
    order = np.array([3, 0, 4, 1, 2])
    second = [views[1][k] for k in order]
    m = match_holes(pair, views[0], second, np.array([10.0]), (150.0, 400.0), 2.0)
    assert len(m.pairs) == 5
    for i, j in m.pairs:
        assert order[j] == i


def test_triangulation_weights_each_observation_by_its_covariance() -> None:
    pair = _pair()
    rng = np.random.default_rng(3)
    X = rng.uniform([-50, -50, 200], [50, 50, 230], (20, 3))
    px = [(X @ R.T + t) @ c.camera_matrix.T for c, R, t in pair.cameras]
    px = [p[:, :2] / p[:, 2:] + rng.normal(0, 0.05, (20, 2)) for p in px]
    plain = triangulate(px, pair.cameras, sigma_px=0.05)
    cov = np.broadcast_to(0.05**2 * np.eye(2), (2, 20, 2, 2))
    weighted = triangulate(px, pair.cameras, point_covariances=cov)
    np.testing.assert_allclose(weighted.points, plain.points, atol=1e-9)
    np.testing.assert_allclose(weighted.covariances, plain.covariances, rtol=1e-6)
    # a camera trusted less pulls less: its point moves towards the other camera's ray
    loose = cov.copy()
    loose[1] *= 100
    skewed = triangulate(px, pair.cameras, point_covariances=loose)
    res = skewed.residuals
    assert np.abs(res[1]).mean() > 5 * np.abs(res[0]).mean()
    with pytest.raises(InvalidInput):
        triangulate(px, pair.cameras)


def test_layout_neighbours_are_rows_and_columns() -> None:
    xy = hole_plate.hole_centres()
    layout = Layout(
        tuple(f"{k:02d}" for k in range(12)),
        np.column_stack([xy, np.zeros(12)]),
        np.full(12, 10.0),
    )
    pairs = neighbour_pairs(layout)
    assert len(pairs) == 16  # 2 rows of 5 pitches and 6 columns
    d = [np.linalg.norm(xy[int(a)] - xy[int(b)]) for a, b in pairs]
    assert set(np.round(d, 6)) == {55.0, 65.0}


def test_calibration_poses_round_trip_and_old_results_still_load() -> None:
    R = _turned(-20.0)
    cal = Calibration(
        {"left": CAM, "right": CAM}, {}, {"right": CameraPose("left", R, [-94.0, 0.0, 34.2])}
    )
    back = to_measurement(from_measurement(cal))
    R_back, t_back = back.pose("right")
    np.testing.assert_allclose(R_back, R)
    np.testing.assert_allclose(t_back, [-94.0, 0.0, 34.2])
    np.testing.assert_allclose(back.pose("left")[0], np.eye(3))
    old = from_measurement(Calibration({"left": CAM, "right": CAM}))
    assert "extrinsics" not in old
    with pytest.raises(InvalidInput, match="stereo"):
        to_measurement(old).pose("right")
    with pytest.raises(InvalidInput, match="no such camera"):
        Calibration({"left": CAM}, {}, {"right": CameraPose("left", R, np.zeros(3))})


def test_hole_scene_draws_each_rim_at_its_diameter_in_the_plane_of_the_centres() -> None:
    tilt = _turned(3.0)  # the measured centres lie on a plane tilted 3 degrees
    nominal = np.array([[0.0, 0, 0], [65, 0, 0], [0, 55, 0], [65, 55, 0]])
    centres = nominal @ tilt.T + [0.01, -0.02, 0.0]
    camera = StationCamera("station 0 left", np.diag([1.0, -1, -1]), np.array([30, 25, 215.0]), CAM)
    scene = hole_scene(
        ("01", "02", "07", "08"), centres, np.array([10.0, 10.02, np.nan, 9.98]), nominal, [camera]
    )
    assert [c.name for c in scene.curves] == ["hole 01 rim", "hole 02 rim", "hole 08 rim"]
    normal = tilt[:, 2]
    for curve, centre, d in zip(scene.curves, centres[[0, 1, 3]], (10.0, 10.02, 9.98), strict=True):
        assert np.linalg.norm(curve.points - centre, axis=1) == pytest.approx(np.full(73, d / 2))
        assert (curve.points - centre) @ normal == pytest.approx(np.zeros(73), abs=1e-9)
    plane = scene.planes[0]
    assert plane.feature == "flatness" and abs(plane.normal @ normal) == pytest.approx(1.0)
    assert plane.size[0] > 65 + 10 and plane.size[1] > 55 + 10
    dev = {d.feature: d for d in scene.deviations}
    assert np.array_equal(dev["hole_07.position"].nominal, nominal[2])
    assert np.array_equal(dev["hole_07.position"].measured, centres[2])
    assert scene.cameras[0].role == "station 0 left" and scene.frame == "part"
