"""The renderer agrees with its own truth, independently of any pipeline."""

import dataclasses
import json

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.special import erf

from app.synth import write_scene
from measurement.calibration.target import TargetSpec
from measurement.camera import CameraIntrinsics, undistort_points
from measurement.synthetic.cameras import RigCamera, SensorSpec, make_intrinsics
from measurement.synthetic.catalog import SynthOptions, calibration_rig
from measurement.synthetic.cells import flange, gauging, room, spheres
from measurement.synthetic.patterns import Dots
from measurement.synthetic.render import RayGrid, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel, expose
from measurement.synthetic.surfaces import Plane
from measurement.synthetic.targets import calibration_views

NOISE = SensorModel(noise_sigma_dn=2.0)


def test_ray_grid_matches_the_exact_inverse_lens_model() -> None:
    intr = make_intrinsics(
        SensorSpec(4000, 3000, 1.85), 6.0, dist_coeffs=(-0.1, 0.05, 0.0005, -0.0003, 0.01)
    )
    rays = RayGrid(intr)
    xs, ys = np.array([0.0, 17.3, 1999.5, 3999.0]), np.array([0.0, 11.0, 1500.2, 2999.0])
    grid = rays.normalised_grid(xs, ys).reshape(-1, 2)
    gx, gy = np.meshgrid(xs, ys)
    exact = undistort_points(np.column_stack([gx.ravel(), gy.ravel()]), intr)
    assert np.abs(grid - exact).max() * intr.camera_matrix[0, 0] < 1e-4  # pixels


def test_calibrate_camera_recovers_the_rendered_camera() -> None:
    """1280 x 960, 14 views, noise 2, blur 0.8. (The corners fed in are OpenCV's detections;
    the renderer's own truth points reproduce the camera to 1e-6.)"""
    cam = calibration_rig(1)[0]
    views = calibration_views(TargetSpec(), [cam], 14, NOISE, np.random.default_rng(3))
    obj, img, err = [], [], []
    for v in views:
        frame = v.frames["c1"]
        ok, corners = cv2.findChessboardCorners(frame, (9, 6))
        assert ok
        corners = cv2.cornerSubPix(
            frame,
            corners,
            (5, 5),
            (-1, -1),
            (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4),
        )
        err.append(corners.reshape(-1, 2) - np.array(v.truth["image_points"]["c1"]))
        obj.append(np.array(v.truth["object_points"], np.float32))
        img.append(corners)
    assert np.sqrt(np.mean(np.concatenate(err) ** 2)) < 0.1  # corners where the truth says
    size = (cam.intrinsics.width, cam.intrinsics.height)
    _, K, _, _, _, std, _, _ = cv2.calibrateCameraExtended(obj, img, size, None, None)
    K0 = cam.intrinsics.camera_matrix
    assert abs(K[0, 0] / K0[0, 0] - 1) < 1e-3 and abs(K[1, 1] / K0[1, 1] - 1) < 1e-3
    # the principal point within 3 of OpenCV's own standard deviations
    assert abs(K[0, 2] - K0[0, 2]) < 3 * std[2, 0] and abs(K[1, 2] - K0[1, 2]) < 3 * std[3, 0]


def test_stereo_and_three_camera_views_match_their_truth() -> None:
    for n in (2, 3):
        cams = calibration_rig(n, scale=0.5)
        (view,) = calibration_views(TargetSpec(), cams, 1, NOISE, np.random.default_rng(n))
        for cam in cams:
            ok, corners = cv2.findChessboardCorners(view.frames[cam.role], (9, 6))
            assert ok, cam.role
            truth = np.array(view.truth["image_points"][cam.role])
            assert np.abs(corners.reshape(-1, 2) - truth).max() < 0.5


def _edge_profile_error(sigma: float, blur_after: bool) -> float:
    """Largest error (px) over the pixel grid's phase of the position of a straight edge
    rendered through a Gaussian PSF, fitted with the exact model: the blurred step integrated
    over each pixel. blur_after: the old way, blurring the integrated pixels instead."""
    K = np.array([[1000.0, 0, 99.5], [0, 1000.0, 49.5], [0, 0, 1]])
    intr = CameraIntrinsics(K, np.zeros(5), 200, 100)
    x = np.arange(88, 113, dtype=np.float64)

    def model(edge: float, s: float) -> np.ndarray:
        def antiderivative(u: np.ndarray) -> np.ndarray:  # of Phi(u / s)
            z = u / s
            return u * 0.5 * (1 + erf(z / np.sqrt(2))) + s * np.exp(-z * z / 2) / np.sqrt(2 * np.pi)

        return antiderivative(x - edge + 0.5) - antiderivative(x - edge - 0.5)

    errors = []
    for phase in np.linspace(0.0, 1.0, 8, endpoint=False):
        edge = 100.0 + phase
        cut = (edge - 99.5) / 1000 * 500  # mm on the plane 500 mm ahead
        step = Plane(lambda xy, c=cut: np.where(xy[:, 0] > c, 1.0, 0.0)[:, None])
        cam = RigCamera(
            "c1", intr, np.eye(3), np.array([0.0, 0.0, -500.0]), 0 if blur_after else sigma
        )
        img = render_radiance(Scene([step]), cam, supersample=16).image[:, :, 0]
        if blur_after:
            img = cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        row = img[50, 88:113]
        fit = least_squares(lambda p, row=row: model(*p) - row, [100.5, sigma])
        errors.append(abs(fit.x[0] - edge))
    return max(errors)


@pytest.mark.parametrize("sigma", [0.8, 1.3])
def test_the_psf_acts_before_pixel_integration(sigma: float) -> None:
    """An edge's image does not lock to the pixel grid: at every phase the rendered profile
    puts the edge where it is (what is left is the area samples' resolution of an edge
    exactly along the grid: 1/300 px at supersample 16). Blurring after integration errs by
    about 0.01 px."""
    assert _edge_profile_error(sigma, blur_after=False) < 0.003
    assert _edge_profile_error(sigma, blur_after=True) > 0.004


def _disk_view(tilt_deg: float) -> tuple[RigCamera, np.ndarray]:
    K = np.array([[2000.0, 0, 319.5], [0, 2000.0, 239.5], [0, 0, 1]])
    intr = CameraIntrinsics(K, np.zeros(5), 640, 480)
    R_cam_plane = cv2.Rodrigues(np.array([np.deg2rad(tilt_deg), 0.0, 0.0]))[0]
    t_cam_plane = np.array([0.9, -0.6, 400.0])
    R_world_cam = R_cam_plane.T
    return RigCamera("c1", intr, R_world_cam, -R_world_cam @ t_cam_plane), R_cam_plane


def _centroid(image: np.ndarray) -> np.ndarray:
    w = 1.0 - image  # the disk is dark (0) on white (1)
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    return np.array([(w * xs).sum(), (w * ys).sum()]) / w.sum()


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0])
def test_disk_centroid_and_the_perspective_offset(tilt_deg: float) -> None:
    """Fronto-parallel: the noise-free disk's intensity centroid is the projected centre
    (0.01 px). Tilted: it is the centre of the image ellipse, offset from the projection of
    the circle's centre by the amount the conic predicts."""
    cam, R_cp = _disk_view(tilt_deg)
    radius = 3.0  # mm: about 15 px
    disk = Dots(np.zeros((1, 2)), np.array([radius]), 0.0, 1.0)
    img = render_radiance(Scene([Plane(disk)]), cam, supersample=16).image[:, :, 0]
    t_cp = -R_cp @ cam.t_world_cam
    H = cam.intrinsics.camera_matrix @ np.column_stack([R_cp[:, 0], R_cp[:, 1], t_cp])
    centre_proj = H[:2, 2] / H[2, 2]
    Hi = np.linalg.inv(H)
    conic = Hi.T @ np.diag([1.0, 1.0, -(radius**2)]) @ Hi
    ellipse_centre = np.linalg.solve(conic[:2, :2], -conic[:2, 2])
    c = _centroid(img)
    assert np.linalg.norm(c - ellipse_centre) < 0.01
    if tilt_deg == 0:
        assert np.linalg.norm(c - centre_proj) < 0.01
    else:
        assert np.linalg.norm(ellipse_centre - centre_proj) > 0.02  # the known bias exists
        assert np.linalg.norm(c - centre_proj) > 0.02


def test_gauge_block_edge_lies_where_the_truth_says() -> None:
    """Noise and blur off: the area-integrated radiance puts the step edge at the silhouette
    of the block (the outermost of its top and bottom edges) within 0.01 px."""
    cam = gauging.camera(scale=0.25, psf_sigma_px=0.0)
    block = gauging.GaugeBlock(50.0, x_mm=30.0, y_mm=0.0, angle=0.0, slide_mm=2.9)
    scene = Scene([gauging._backlight(), block.surface()], background=(0.02,))
    img = render_radiance(scene, cam, supersample=16).image[:, :, 0]
    corners = block.corners()
    from measurement.camera import project_points

    # +x end face: bottom corners 1, 2 and top corners 5, 6. Lens distortion bends the
    # edges' images, so sample each 3D edge densely and interpolate its image at each row.
    u = np.linspace(0, 1, 4001)[:, None]
    edges = [
        project_points(cam.world_to_cam(corners[i] + u * (corners[j] - corners[i])), cam.intrinsics)
        for i, j in ((1, 2), (5, 6))
    ]
    lo = max(e[:, 1].min() for e in edges)
    hi = min(e[:, 1].max() for e in edges)
    rows = np.arange(int(lo) + 3, int(hi) - 3, 7)
    errs = []
    for v in rows:
        truth = max(
            np.interp(v, *(e[:, ::-1].T if e[0, 1] < e[-1, 1] else e[::-1, ::-1].T)) for e in edges
        )
        # Area conservation: over a window from fully dark to fully bright, the summed
        # backlight coverage is (window end + 0.5) - edge position, for any slant.
        a0, b0 = int(truth) - 4, int(truth) + 5
        coverage = (img[v, a0 : b0 + 1] - gauging.PART) / (gauging.BACKLIGHT - gauging.PART)
        errs.append((b0 + 0.5 - coverage.sum()) - truth)
    assert np.abs(errs).max() < 0.01, errs


@pytest.mark.parametrize("model", ["gaussian", "sensor"])
def test_flat_field_noise_matches_the_model(model: str) -> None:
    sensor = (
        SensorModel(noise_sigma_dn=3.0)
        if model == "gaussian"
        else SensorModel(
            bit_depth=16, white_level=4000.0, gain_e_per_dn=2.0, read_noise_e=6.0, black_level=100.0
        )
    )
    frame = expose(np.full((400, 500), 0.5), sensor, np.random.default_rng(5)).astype(float)
    mean_expected = sensor.black_level + 0.5 * (sensor.white_level - sensor.black_level)
    assert abs(frame.mean() / mean_expected - 1) < 0.05
    assert abs(frame.var() / sensor.expected_variance_dn(mean_expected) - 1) < 0.05


def test_dense_scenes_have_consistent_depth() -> None:
    rng = np.random.default_rng(2)
    cams = flange.rig(scale=0.25)
    cap = flange.flange_capture(1200.0, 20.0, -10.0, cams, NOISE, rng)
    depth = cap.depth["left"]
    n = np.array(cap.truth["normal_world"])
    d = cap.truth["plane_world"][3]
    K = cams[0].intrinsics
    ys, xs = np.mgrid[0 : K.height : 7, 0 : K.width : 7]
    xy = undistort_points(np.column_stack([xs.ravel(), ys.ravel()]), K)
    rays = np.column_stack([xy, np.ones(len(xy))])
    z_plane = -d / (rays @ n)  # Z where each pixel's ray meets the flange plane
    on_face = np.abs(depth[ys.ravel(), xs.ravel()] - z_plane) < 1.0
    assert on_face.sum() > 30  # the face covers part of the image
    assert np.abs(depth[ys.ravel(), xs.ravel()][on_face] - z_plane[on_face]).max() < 1e-6
    room_cams = room.rig(scale=0.1)
    rcap = room.room_capture(room_cams, NOISE, rng)
    far_wall = room.ROOM[1] / 2 - room_cams[0].t_world_cam[1]
    d = rcap.depth["left"]
    h, w = d.shape
    # just left of the optical axis the ray meets the far wall, square to the axis
    assert np.allclose(d[h // 2 - 2 : h // 2 + 2, w // 2 - 6 : w // 2 - 2], far_wall)


def test_coded_artefact_is_uniquely_coded() -> None:
    art = spheres.coded_artefact(np.random.default_rng(4))
    assert len(art.diameters) == 11 and set(art.diameters) <= set(spheres.DIAMETERS)
    gaps = np.linalg.norm(np.diff(art.centres, axis=0), axis=1)
    assert all(np.isclose(g, spheres.SPACINGS).any() for g in gaps)
    assert len(set(art.triplets())) == 9


def test_synth_command_writes_frames_and_truth(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = write_scene("calibration", tmp_path, SynthOptions(scale=0.25, views=2, cameras=2))
    truth = json.loads(path.read_text())
    assert set(truth["captures"]) == {"view00", "view01"}
    for cap in truth["captures"].values():
        for role, name in cap["frames"].items():
            frame = cv2.imread(str(tmp_path / name), cv2.IMREAD_UNCHANGED)
            assert frame.shape == (240, 320)
            assert len(cap["truth"]["image_points"][role]) == 54


def test_a_plates_bore_shows_where_its_rims_project() -> None:
    """The perforated plate against the top-rim model's geometry (two codes, one truth): on
    the side of a hole away from the camera, the top face ends at the top rim's image and
    the bore's wall at the bottom rim's (noise and blur off; to 0.2 px, what reading the
    pixels' half-level crossings between their centres allows)."""
    from measurement.holes.stereo import ideal_camera
    from measurement.holes.top_rim import HoleIn3D, HoleSection, predict_profiles
    from measurement.synthetic.cells import hole_plate

    cam = dataclasses.replace(hole_plate.rig(0.25)[0], psf_sigma_px=0.0)
    R, t = hole_plate.station_pose(1)
    plate = hole_plate.plate_surface(R, t, hole_plate.PlateFlaws.none())
    image = render_radiance(Scene([plate], background=(0.0,)), cam, supersample=16).image[:, :, 0]
    hole = 3
    centre = cam.world_to_cam((np.r_[hole_plate.hole_centres()[hole], 0.0] @ R.T + t)[None])[0]
    normal = cam.R_world_cam.T @ (R @ np.array([0.0, 0.0, 1.0]))
    posed = (ideal_camera(cam.intrinsics), np.eye(3), np.zeros(3))
    p = predict_profiles(
        posed, cam.intrinsics, HoleIn3D(centre, 5.0, normal), HoleSection(2.0, 0.0), 360
    )
    far = np.flatnonzero(p.bottom < -2.5)
    assert far.size > 10
    s = np.arange(-8.0, 3.0, 0.05)
    for k in far[:: max(1, far.size // 8)]:
        xy = p.starts[k] + s[:, None] * p.directions[k]
        profile = cv2.remap(
            image.astype(np.float32),
            xy[:, 0].astype(np.float32)[None],
            xy[:, 1].astype(np.float32)[None],
            cv2.INTER_LINEAR,
        )[0]
        top, wall = profile[-1], profile[np.argmin(np.abs(s - p.bottom[k] / 2))]
        # the top face ends at 0, the wall at the bottom rim (half-level crossings)
        rim = s[np.flatnonzero(profile > (top + wall) / 2)[0]]
        opening = s[np.flatnonzero(profile > wall / 2)[0]]
        assert abs(rim) < 0.2 and abs(opening - p.bottom[k]) < 0.2, (k, rim, opening, p.bottom[k])
