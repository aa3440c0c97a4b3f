"""Chessboard corners from edge-line intersections against the rendered truth."""

import numpy as np

from measurement.calibration.corners import refine_chessboard_corners
from measurement.calibration.detect import _grey8, _refine_corners, detect_target
from measurement.synthetic.capture import image_points, shoot
from measurement.synthetic.cells import gauging
from measurement.synthetic.sensor import SensorModel


def test_edge_lines_beat_cornersubpix_on_a_rendered_board() -> None:
    cam = gauging.camera(0.5, psf_sigma_px=0.8)
    scene, truth = gauging.reference_plane_setup(cam)
    sensor = SensorModel(noise_sigma_dn=2.0)
    img = shoot(scene, [cam], sensor, np.random.default_rng(0))[0]["c1"]
    target = gauging.CALIBRATION_TARGET
    R, t = np.array(truth["R_world_board"]), np.array(truth["t_world_board"])
    true_px = np.array(image_points(cam, target.object_points() @ R.T + t))
    lines = detect_target(img, target).points
    grid = lines.reshape(target.rows, target.cols, 2)
    # cornerSubPix from the refined corners settles where cornerSubPix alone would
    subpix = _refine_corners(_grey8(img), lines, target)
    rms = lambda p: float(np.sqrt(((p - true_px) ** 2).sum(axis=1).mean()))  # noqa: E731
    assert rms(lines) < 0.75 * rms(subpix), (rms(lines), rms(subpix))
    assert rms(lines) < 0.035
    # a corner the edges cannot be fitted at (blank image) keeps its position
    blank = np.full_like(img, 128)
    assert np.array_equal(refine_chessboard_corners(blank, grid), grid)
