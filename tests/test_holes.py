"""hole_array on the rendered paper-000 cell at quarter scale (1000 x 750 px), with the rig
calibrated from rendered chessboard views (never from the truth): circle-grid pitches,
stitched hole positions, repeatability, flaw robustness, failing stations, baselines."""

import numpy as np
import pytest
from pydantic import TypeAdapter

from measurement.holes.baselines import hough_holes, kmedoid_holes
from measurement.holes.extract import EdgeEnhancement, RegionLimits, extract_holes
from measurement.holes.stereo import StereoPair, match_holes, triangulate_holes
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, PipelineResult
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import hole_plate
from measurement.synthetic.sensor import SensorModel

SCALE = 0.25
SENSOR = SensorModel(blur_sigma_px=0.8, noise_sigma_dn=2.0)
PIPELINE = get_pipeline("hole_array")


@pytest.fixture(scope="module")
def cell():
    cams = hole_plate.rig(SCALE)
    calibration = hole_plate.calibrate_rig(cams, 8, SENSOR, np.random.default_rng(11))
    flaws = hole_plate.PlateFlaws.random(np.random.default_rng(12))
    clean = hole_plate.PlateFlaws(flaws.burrs[:0], np.zeros((0, 2)), np.zeros((0, 2)))
    radiances = {
        k: hole_plate.station_radiances(k, cams, flaws, turn)
        for k, turn in ((0, 1.2), (1, -0.8), (2, 0.5))
    }
    clean_station = hole_plate.station_radiances(1, cams, clean, -0.8)
    params = TypeAdapter(PIPELINE.params_type).validate_python(hole_plate.recipe_params(cams[0]))
    return cams, calibration, radiances, clean_station, params


def _frames(radiance, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {role: exposure(r, SENSOR, rng) for role, r in radiance.items()}


def _run(cell, stations: dict[int, dict[str, np.ndarray]]) -> PipelineResult:
    _, calibration, _, _, params = cell
    images = [
        InputImage(role, f"s{k}_{role}.png", px, k)
        for k, f in stations.items()
        for role, px in f.items()
    ]
    return PIPELINE.run(images, calibration, params, lambda f, s: None)


def _positions(result: PipelineResult) -> dict[str, np.ndarray]:
    values = {f.name: f.value for f in result.features}
    return {
        h: np.array([values[f"hole_{h}.{a}"] for a in "xyz"])
        for h in (f"{k:02d}" for k in range(1, 13))
        if np.isfinite(values.get(f"hole_{h}.x", np.nan))
    }


def test_circle_grid_pitches_are_10_mm(cell) -> None:
    cams, calibration, *_ = cell
    capture = hole_plate.circle_grid_capture(cams, SENSOR, np.random.default_rng(5))
    stereo = StereoPair.of(*((calibration.camera(c.role), *calibration.pose(c.role)) for c in cams))
    limits = RegionLimits.for_diameters(
        np.array([5.0]), cams[0].intrinsics.camera_matrix[0, 0], (150, 400)
    )
    views = [
        extract_holes(
            capture.frames[c.role], calibration.camera(c.role), limits, EdgeEnhancement()
        ).holes
        for c in cams
    ]
    m = match_holes(stereo, *views, np.array([5.0]), (150.0, 400.0), 2.0)
    assert len(m.pairs) == 88
    centres = triangulate_holes(stereo, *views, m).centres
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    pitches = d[np.triu(np.abs(d - 10.0) < 1.0, 1)]
    assert len(pitches) == 157
    err = pitches - 10.0
    # paper: 0.0068 mean, 0.0023 std; the limits 0.002 and 0.001 mm hold at full
    # scale (bench holes); a quarter-scale pixel is 4x larger
    assert abs(err.mean()) < 0.004 and err.std() < 0.003


def test_stitched_positions_match_the_truth(cell) -> None:
    _, _, radiances, _, _ = cell
    result = _run(cell, {k: _frames(r, 100 + k) for k, r in radiances.items()})
    status = {f.name: f for f in result.features if f.name.startswith("station_")}
    assert [status[f"station_{k}.holes"].value for k in range(3)] == [6, 8, 6]
    assert all(f.details["status"] == "ok" for f in status.values())
    positions = _positions(result)
    assert len(positions) == 12
    nominal = {f"{k + 1:02d}": np.r_[xy, 0.0] for k, xy in enumerate(hole_plate.hole_centres())}
    err = np.array([positions[h] - nominal[h] for h in positions])
    rms = np.sqrt(np.mean(np.sum(err**2, axis=1)))
    assert rms < 0.03  # the limit (paper: under 0.1 mm)
    values = {f.name: f for f in result.features}
    assert all(abs(values[f"hole_{h}.diameter"].value - 10.0) < 0.01 for h in positions)
    assert values["flatness"].value < 0.06
    assert abs(values["pitch_01_02"].value - 65.0) < 0.01
    # the stated uncertainties hold the calibration's share (the rig was calibrated from 8
    # rendered views) and so describe the errors
    u = np.array([[values[f"hole_{h}.{a}"].uncertainty for a in "xyz"] for h in positions])
    share = np.array(
        [[values[f"hole_{h}.{a}"].details["u_calibration"] for a in "xyz"] for h in positions]
    )
    assert np.all(share > 0) and np.all(share < u)
    z_rms = np.sqrt(np.mean((err / u) ** 2))
    assert 0.5 < z_rms < 1.8, z_rms
    # every station's stages are timed, and intermediate stage images come back
    assert {"station0.extract", "station1.stereo", "stitch", "features"} <= set(result.stage_ms)
    assert any(o.name == "station1_left_stages.png" for o in result.overlays)


def test_repeated_captures_agree(cell) -> None:
    _, _, radiances, _, _ = cell
    runs = [
        _positions(_run(cell, {k: _frames(r, 200 + 10 * n + k) for k, r in radiances.items()}))
        for n in range(5)
    ]
    stacked = np.array([[run[h] for h in sorted(run)] for run in runs])  # (5, 12, 3)
    deviation = np.linalg.norm(stacked - stacked.mean(axis=0), axis=2)
    # paper: under 0.03 mm; the 0.01 mm holds at full scale (bench holes), and a
    # quarter-scale pixel is 4x larger
    assert deviation.max() < 0.02


def test_burrs_defects_and_highlights_do_not_move_centres(cell) -> None:
    cams, calibration, radiances, clean, _ = cell
    stereo = StereoPair.of(*((calibration.camera(c.role), *calibration.pose(c.role)) for c in cams))
    limits = RegionLimits.for_diameters(
        np.array([10.0]), cams[0].intrinsics.camera_matrix[0, 0], (150, 400)
    )
    centres = []
    for radiance in (radiances[1], clean):
        frames = _frames(radiance, 7)
        views = [
            extract_holes(
                frames[c.role], calibration.camera(c.role), limits, EdgeEnhancement()
            ).holes
            for c in cams
        ]
        m = match_holes(stereo, *views, np.array([10.0]), (150.0, 400.0), 2.0)
        c = triangulate_holes(stereo, *views, m).centres
        centres.append(c[np.lexsort((c[:, 1], c[:, 0]))])
    assert len(centres[0]) == len(centres[1]) == 8
    assert np.linalg.norm(centres[0] - centres[1], axis=1).max() < 0.01


def test_a_failing_station_keeps_the_others(cell) -> None:
    cams, _, radiances, _, _ = cell
    frames = {k: _frames(r, 300 + k) for k, r in radiances.items()}
    # occlude hole 06 (seen by station 2 only) in the left frame
    frames[2]["left"] = hole_plate.cover_hole(frames[2]["left"], cams[0], 2, 5, turn_deg=0.5)
    result = _run(cell, frames)
    values = {f.name: f for f in result.features}
    s2 = values["station_2.holes"]
    assert s2.value == 5 and s2.details["status"] == "incomplete" and "06" in s2.details["error"]
    assert not np.isfinite(values["hole_06.position"].value)
    assert (
        "hole 06 was in view of both cameras at station 2 but not found"
        in (values["hole_06.position"].details["not_measured"])
    )
    assert np.isfinite(values["hole_12.position"].value)
    # stations 0 and 2 share no hole: station 2 cannot be stitched, station 0 is kept
    result = _run(cell, {0: frames[0], 2: frames[2]})
    values = {f.name: f for f in result.features}
    assert values["station_0.holes"].value == 6
    assert values["station_2.holes"].value == 0
    assert "shares 0 hole(s)" in values["station_2.holes"].details["error"]
    assert np.isfinite(values["hole_01.position"].value)
    assert "station 2" in values["hole_12.position"].details["not_measured"]


def test_baselines_run_on_the_same_frames(cell) -> None:
    cams, calibration, radiances, _, _ = cell
    frames = _frames(radiances[1], 9)
    limits = RegionLimits.for_diameters(
        np.array([10.0]), cams[0].intrinsics.camera_matrix[0, 0], (150, 400)
    )
    stereo = StereoPair.of(*((calibration.camera(c.role), *calibration.pose(c.role)) for c in cams))
    for detect in (
        lambda f, c: hough_holes(f, c, limits, EdgeEnhancement()),
        lambda f, c: kmedoid_holes(f, c, limits, EdgeEnhancement(), np.random.default_rng(0)),
    ):
        views = [detect(frames[c.role], calibration.camera(c.role)) for c in cams]
        assert len(views[0]) >= 6
        m = match_holes(stereo, *views, np.array([10.0]), (150.0, 400.0), 3.0)
        assert len(triangulate_holes(stereo, *views, m).centres) >= 4
