"""sphere_target (paper 003) on rendered image sets of the coded artefact with the exact
calibration: centres, lengths and the TCP against the truth, the cone-corrected centre
against the ellipse centre, path errors against a robot log with known errors, and the
refusals (a calibration that does not close, too few spheres, a log that does not cover the
stops)."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.services.recipes import validate_params
from measurement.camera import RigSolution, project_points
from measurement.errors import DegenerateFit, InvalidInput, MeasurementError
from measurement.images import to_grey
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, PipelineResult
from measurement.spheres.cone import fit_cone
from measurement.spheres.outline import outlines
from measurement.spheres.path import Stop, path_errors
from measurement.spheres.robot_log import parse_robot_log
from tests.support import sphere_frames as sf

PIPE = get_pipeline("sphere_target")


def _run(stops: range, path: bool = False, files: tuple = (), calibration=None) -> PipelineResult:
    params = validate_params(PIPE, sf.recipe_params(path))
    cal = calibration or sf.sphere_cell().calibration
    return PIPE.run(sf.images(stops), cal, params, lambda f, s: None, files)


def _features(res: PipelineResult) -> dict:
    return {f.name: f for f in res.features}


def test_one_set_measures_the_tcp_and_the_spheres_against_the_truth() -> None:
    res = _run(range(1))
    f = _features(res)
    R_true, tcp = sf.true_tcp(0)
    for axis, name in enumerate(("tcp_x", "tcp_y", "tcp_z")):
        err = f[name].value - tcp[axis]
        # measured on these renders: errors 0.01-0.05 mm at half resolution, u 0.04-0.1 mm
        assert abs(err) < max(3 * f[name].uncertainty, 0.05), (name, err, f[name].uncertainty)
        assert f[name].uncertainty < 0.3
    turn = Rotation.from_euler("xyz", [f[f"tcp_r{a}"].value for a in "xyz"], degrees=True)
    assert np.rad2deg((turn * Rotation.from_matrix(R_true).inv()).magnitude()) < 0.02
    assert f["spheres_used"].value >= 9
    assert f["length_error_rms"].value < 0.15
    ok = [k for k, v in f.items() if k.startswith("sphere_") and v.value is not None]
    assert len(ok) == f["spheres_used"].value
    assert {o.name for o in res.overlays} == {"c1_spheres.png", "c2_spheres.png", "c3_spheres.png"}
    assert res.scene is not None and len(res.scene.spheres) >= 9 and len(res.scene.cameras) == 3


def test_the_cone_axis_is_the_centre_image_not_the_ellipse_centre() -> None:
    """The naive method triangulates the outlines' centres: off the optical axis they miss
    the centre's image by tenths of a pixel, a bias the cone's axis does not have."""
    c = sf.sphere_cell()
    frames = sf.stop_frames(0)
    cam = c.cameras[0]
    expected = project_points(sf.true_centres(0), cam.intrinsics)
    cone_err, ellipse_err = [], []
    for o in outlines(to_grey(frames[cam.role])):
        if o.coverage < 0.9:
            continue
        seen = fit_cone(o.points, cam.intrinsics).centre_image(cam.intrinsics)
        k = int(np.argmin(np.linalg.norm(expected - seen, axis=1)))
        cone_err.append(np.linalg.norm(seen - expected[k]))
        ellipse_err.append(np.linalg.norm(o.coarse.centre - expected[k]))
    assert len(cone_err) >= 7
    assert np.median(cone_err) < 0.06 and np.median(ellipse_err) > 3 * np.median(cone_err)


def test_a_path_job_reports_each_stop_and_iso_9283() -> None:
    stops = range(4)
    log, errors = sf.robot_log(stops, error_mm=0.3)
    res = _run(stops, path=True, files=(sf.log_file(log),))
    f = _features(res)
    for k in stops:
        assert f[f"stop_{k}.position_error"].value is not None
    # the alignment absorbs what the stops' errors share; what is left is each stop's own
    left = errors - errors.mean(axis=0)
    measured = np.array(
        [[f[f"stop_{k}.position_error"].details[f"d{a}"] for a in "xyz"] for k in stops]
    )
    assert np.sqrt(np.mean((measured + left) ** 2)) < 0.12, (measured, -left)
    assert f["iso9283.RP_l"].not_measured is not None  # no pose visited twice
    assert 0.05 < f["path.alignment_rms"].value < 0.5
    assert res.files and res.files[0].name == "stop_errors.csv"
    assert res.files[0].content.decode().count("\n") == len(stops) + 1


def test_iso_9283_repeatability_of_repeated_visits() -> None:
    """Five commanded poses visited four times each, the attained positions scattered by a
    known amount, one pose off by 0.4 mm: RP as ISO 9283 defines it, and that pose's AP the
    largest (the fitted base frame takes out only what the poses share)."""
    rng = np.random.default_rng(2)
    stops, attained = [], []
    commanded = [
        np.array(p, dtype=float)
        for p in (
            [1000, 0, 500],
            [1200, 300, 600],
            [800, -200, 700],
            [900, 250, 400],
            [1100, -150, 800],
        )
    ]
    for n in range(20):
        c = commanded[n % 5]
        a = c + np.array([0.4, 0, 0]) * (n % 5 == 0) + rng.normal(0, 0.03, 3)
        attained.append(a)
        stops.append(
            Stop(n, float(n), np.eye(3), a, np.eye(3) * 1e-4, np.eye(3) * 1e-8, np.eye(3), c)
        )
    res = path_errors(stops)
    assert len(res.poses) == 5 and all(len(p.visits) == 4 for p in res.poses)
    for p in res.poses:
        visits = np.array([attained[v] for v in p.visits])
        bary = visits.mean(axis=0)
        dist = np.linalg.norm(visits - bary, axis=1)
        assert p.rp_l == pytest.approx(dist.mean() + 3 * dist.std(ddof=1), rel=0.05, abs=0.005)
    worst = max(res.poses, key=lambda p: p.ap_p)
    assert worst.visits == (0, 5, 10, 15) and worst.ap_p > 0.2


def test_a_calibration_that_does_not_close_is_refused() -> None:
    cal = sf.sphere_cell().calibration
    broken = replace(cal, rig=RigSolution("pairwise", 0.5, 3.0))
    with pytest.raises(MeasurementError, match="does not close"):
        _run(range(1), calibration=broken)


def test_a_pairwise_rig_is_measured_with_a_warning() -> None:
    cal = replace(sf.sphere_cell().calibration, rig=RigSolution("pairwise", 0.01, 0.1))
    f = _features(_run(range(1), calibration=cal))
    assert "pair by pair" in str(f["tcp_x"].details["warning"])


def test_a_log_that_misses_a_stop_is_refused() -> None:
    log, _ = sf.robot_log(range(2))
    with pytest.raises(InvalidInput, match="does not cover"):
        _run(range(3), path=True, files=(sf.log_file(log),))


def test_too_few_spheres_are_refused() -> None:
    """Two spheres: the pose needs three."""
    frames = sf.stop_frames(0)
    c = sf.sphere_cell()
    R, t = sf.stop_pose(0)
    world = c.artefact.centres @ R.T + t
    masked = {}
    for cam in c.cameras:
        px = project_points(cam.world_to_cam(world), cam.intrinsics)
        img = frames[cam.role].copy()
        bg = np.median(img)
        yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
        for p in px[2:]:
            img[(xx - p[0]) ** 2 + (yy - p[1]) ** 2 < 40**2] = bg
        masked[cam.role] = img
    images = [InputImage.of(r, f"{r}.png", m) for r, m in masked.items()]
    params = validate_params(PIPE, sf.recipe_params())
    with pytest.raises(MeasurementError, match="needs 3"):
        PIPE.run(images, c.calibration, params, lambda f, s: None)


def test_robot_log_refusals() -> None:
    good = b"t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0,0\n1,1,2,3,1,0,0,0\n"
    assert len(parse_robot_log(good).times) == 2
    for bad, why in (
        (b"t,x,y,z\n0,1,2,3\n", "lacks qw"),
        (b"t,x,y,z,qw,qx,qy,qz\n0,1,2,3,2,0,0,0\n", "line 2"),
        (b"t,x,y,z,qw,qx,qy,qz\n1,1,2,3,1,0,0,0\n0,1,2,3,1,0,0,0\n", "must rise"),
        (b"t,x,y,z,qw,qx,qy,qz\n0,1,nan,3,1,0,0,0\n", "not finite"),
        (b"\x89PNG\r\n\x1a\n\x00\x00", "not"),
        (b"t,x,y,z,qw,qx,qy,qz\n", "no rows"),
        (b"t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0," + b"1" * 200_000 + b"\n", "not readable"),
    ):
        with pytest.raises(InvalidInput, match=why):
            parse_robot_log(bad)


def test_a_sphere_whose_diameter_is_not_the_artefacts_is_left_out() -> None:
    """The recipe says sphere 5 is 10 mm larger than it is: identified by its position, it
    is left out of the pose with the reason."""
    raw = sf.recipe_params()
    raw["spheres"][4]["diameter"] += 10.0
    params = validate_params(PIPE, raw)
    res = PIPE.run(sf.images(range(1)), sf.sphere_cell().calibration, params, lambda f, s: None)
    f = _features(res)
    assert f["sphere_5.residual"].value is None
    assert "diameter" in str(f["sphere_5.residual"].not_measured)
    assert f["sphere_4.residual"].value is not None


def test_an_outline_cut_short_is_not_fitted_as_a_whole() -> None:
    """Half of a sphere's outline covered in one view: that view does not measure it (its
    coverage says so), the other two still do."""
    c = sf.sphere_cell()
    R, t = sf.stop_pose(0)
    world = c.artefact.centres @ R.T + t
    cam = c.cameras[1]
    px = project_points(cam.world_to_cam(world[5:6]), cam.intrinsics)[0]
    frames = dict(sf.stop_frames(0))
    img = frames[cam.role].copy()
    x, y = int(px[0]), int(px[1])
    img[y - 60 : y + 60, x : x + 60] = np.median(img)  # the right half, background
    frames[cam.role] = img
    images = [InputImage.of(r, f"{r}.png", m) for r, m in frames.items()]
    params = validate_params(PIPE, sf.recipe_params())
    res = PIPE.run(images, c.calibration, params, lambda f, s: None)
    views = _features(res)["sphere_6.residual"].details["views"]
    assert "c2" not in str(views) and "c1" in str(views), views


def test_stops_without_timestamps_take_the_logs_still_stretches() -> None:
    """A browser upload carries no capture times: the log's stretches of rows standing
    still are the stops, in order; a log with another number of them is refused."""
    stops = range(3)
    log, _ = sf.robot_log(stops)
    untimed = [InputImage.of(i.role, i.name, i.pixels(), i.group) for i in sf.images(stops)]
    params = validate_params(PIPE, sf.recipe_params(path=True))
    cal = sf.sphere_cell().calibration
    res = PIPE.run(untimed, cal, params, lambda f, s: None, (sf.log_file(log),))
    assert _features(res)["stop_2.position_error"].value is not None
    short, _ = sf.robot_log(range(2))
    with pytest.raises(InvalidInput, match="stands still 2 times for the job's 3 stops"):
        PIPE.run(untimed, cal, params, lambda f, s: None, (sf.log_file(short),))


def test_a_log_sampled_while_moving_has_its_stops_where_it_stood() -> None:
    """A controller's log at 10 Hz through three stops and the moves between them: the
    rows while it moves are no stops."""
    rows = ["t,x,y,z,qw,qx,qy,qz"]
    t = 0.0
    for stop in range(3):
        for _ in range(20):  # 2 s standing
            rows.append(f"{t:.1f},{100.0 * stop},0,0,1,0,0,0")
            t += 0.1
        for k in range(1, 10):  # 1 s moving 100 mm
            rows.append(f"{t:.1f},{100.0 * stop + 10 * k},0,0,1,0,0,0")
            t += 0.1
    log = parse_robot_log("\n".join(rows).encode())
    assert np.allclose(log.stops(), [0.95, 3.85, 6.75])


def test_a_calibration_with_covariance_states_its_share() -> None:
    """Every camera's intrinsics and pose with a covariance (a rig calibrated pair by
    pair): the TCP states the calibration's share, also from small outlines."""
    cal = sf.sphere_cell().calibration
    names = ("fx", "fy", "cx", "cy")
    cams = {
        r: replace(c, covariance=np.diag([0.5, 0.5, 0.3, 0.3]) ** 2, covariance_params=names)
        for r, c in cal.cameras.items()
    }
    poses = {
        r: replace(p, covariance=np.diag([1e-5] * 3 + [0.05] * 3 + [0.1] * 8) ** 2)
        for r, p in cal.poses.items()
    }
    shared = replace(cal, cameras=cams, poses=poses, rig=RigSolution("pairwise", 0.001, 0.01))
    f = _features(_run(range(1), calibration=shared))
    u_cal = f["tcp_z"].details["u_calibration"]
    assert isinstance(u_cal, float) and 0 < u_cal < f["tcp_z"].uncertainty


def test_two_spheres_overlapping_in_a_view_are_not_one_sphere() -> None:
    """Two bright discs that touch are one blob: its outline is no sphere's cone and is
    refused, not fitted as a sphere between them."""
    cam = sf.sphere_cell().cameras[0].intrinsics
    img = np.full((cam.height, cam.width), 20.0)
    yy, xx = np.mgrid[0 : cam.height, 0 : cam.width]
    for x in (1300, 1335):
        img[(xx - x) ** 2 + (yy - 900) ** 2 < 25**2] = 200.0
    found = outlines(img)
    assert len(found) == 1
    with pytest.raises(DegenerateFit, match="overlapping"):
        fit_cone(found[0].points, cam)


def test_a_tool_rotation_a_little_off_does_not_turn_the_positions() -> None:
    """The paper's path (16 stops 70 mm apart along x at one orientation), a perfect robot,
    the recipe's tool rotation 0.5 deg off: the positions' errors stay at the noise's
    size (1.3 mm RMS when the orientations' tiny u steered the base's rotation)."""
    R_rig_base = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    t_rig_base = np.array([0.0, 500.0, 3500.0])
    off = Rotation.from_euler("x", 0.5, degrees=True).as_matrix()
    R_log = Rotation.from_euler("xyz", [180, 0, 20], degrees=True).as_matrix()
    stops = []
    for k in range(16):
        p = np.array([1228.0 - 70 * k, 955.0, 1890.0])
        stops.append(
            Stop(
                k,
                float(k),
                R_rig_base @ R_log @ off,
                R_rig_base @ p + t_rig_base,
                np.eye(3) * 0.03**2,
                np.eye(3) * 1e-8,
                R_log,
                p,
            )
        )
    res = path_errors(stops)
    assert max(np.linalg.norm(e.position) for e in res.errors) < 0.02
