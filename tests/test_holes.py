"""hole_array on the rendered paper-000 cell at quarter scale (1000 x 750 px), with the rig
calibrated from rendered chessboard views (never from the truth): circle-grid pitches,
stitched hole positions on a 2 mm plate whose holes show their bores, the top rim against a
thin plate's and against a recipe that leaves the bores out, uncertainties that the job's
own residuals inflate, repeatability, flaw robustness, failing stations, baselines."""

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
SENSOR = SensorModel(noise_sigma_dn=2.0)
PIPELINE = get_pipeline("hole_array")
TURNS = {0: 1.2, 1: -0.8, 2: 0.5}
THIN = hole_plate.PlateBuild(thickness_mm=0.0)
CHAMFERED = hole_plate.PlateBuild(thickness_mm=2.0, chamfer_mm=0.1)
# a station's 8 holes, flat to the rendering, read flatter than this at quarter scale
STATION_FLATNESS_MM = 0.06


@pytest.fixture(scope="module")
def cell():
    cams = hole_plate.rig(SCALE)
    calibration = hole_plate.calibrate_rig(cams, 8, SENSOR, np.random.default_rng(11))
    flaws = hole_plate.PlateFlaws.random(np.random.default_rng(12))
    radiances = {k: hole_plate.station_radiances(k, cams, flaws, t) for k, t in TURNS.items()}
    others = {
        "thin": hole_plate.station_radiances(1, cams, flaws, TURNS[1], build=THIN),
        "clean": hole_plate.station_radiances(1, cams, hole_plate.PlateFlaws.none(), TURNS[1]),
        "chamfered": hole_plate.station_radiances(1, cams, flaws, TURNS[1], build=CHAMFERED),
    }
    return cams, calibration, radiances, others, _params(cams, hole_plate.PlateBuild())


def _params(cams, build: hole_plate.PlateBuild):  # type: ignore[no-untyped-def]
    return TypeAdapter(PIPELINE.params_type).validate_python(
        hole_plate.recipe_params(cams[0], build=build)
    )


def _frames(radiance, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {role: exposure(r, SENSOR, rng) for role, r in radiance.items()}


def _run(cell, stations: dict[int, dict[str, np.ndarray]], params=None) -> PipelineResult:
    _, calibration, _, _, default = cell
    images = [
        InputImage.of(role, f"s{k}_{role}.png", px, k)
        for k, f in stations.items()
        for role, px in f.items()
    ]
    return PIPELINE.run(images, calibration, params or default, lambda f, s: None)


def _positions(result: PipelineResult) -> dict[str, np.ndarray]:
    values = {f.name: f.value for f in result.features}
    return {
        h: np.array([values[f"hole_{h}.{a}"] for a in "xyz"])
        for h in (f"{k:02d}" for k in range(1, 13))
        if values.get(f"hole_{h}.x") is not None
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
    # diameters of the top rims: within their stated u (a hole seen at one station only, near
    # the frame's edge, is the least certain), most of them within 0.01 mm
    diameters = [values[f"hole_{h}.diameter"] for h in positions]
    assert all(abs(d.value - 10.0) < 3 * d.uncertainty for d in diameters)
    assert np.median([abs(d.value - 10.0) for d in diameters]) < 0.01
    assert values["flatness"].value < 0.08
    assert abs(values["pitch_01_02"].value - 65.0) < 0.02
    # the stated uncertainties hold the calibration's share (the rig was calibrated from 8
    # rendered views) and so describe the errors
    u = np.array([[values[f"hole_{h}.{a}"].uncertainty for a in "xyz"] for h in positions])
    share = np.array(
        [[values[f"hole_{h}.{a}"].details["u_calibration"] for a in "xyz"] for h in positions]
    )
    assert np.all(share > 0) and np.all(share < u)
    z_rms = np.sqrt(np.mean((err / u) ** 2))
    assert 0.4 < z_rms < 1.8, z_rms
    # every station's stages are timed, and intermediate stage images come back
    assert {"station0.extract", "station1.rims", "stitch", "features"} <= set(result.stage_ms)
    assert any(o.name == "station1_left_stages.png" for o in result.overlays)


def _station_flatness_and_diameters(cell, frames, params) -> tuple[float, np.ndarray]:
    values = {f.name: f for f in _run(cell, {1: frames}, params).features}
    diameters = [values[f"hole_{h}.diameter"].value for h in ("02", "03", "04", "08", "09")]
    return values["flatness"].value, np.array(diameters) - hole_plate.HOLE_DIAMETER


def test_holes_with_bores_are_measured_at_their_top_rims(cell) -> None:
    """One station of 8 holes: a 2 mm plate, whose bores show on the side of each hole away
    from each camera, reads as wide as a thin plate, and about as flat; the same plate
    measured as if it were thin (the recipe without its thickness) fits the bores' bottom
    rims on that side and reads its holes 0.03-0.06 mm small. (At full scale the flatness
    tells them apart as well: bench holes.)"""
    cams, _, radiances, others, params = cell
    thick = _station_flatness_and_diameters(cell, _frames(radiances[1], 5), params)
    thin = _station_flatness_and_diameters(cell, _frames(others["thin"], 5), _params(cams, THIN))
    unmodelled = _station_flatness_and_diameters(
        cell, _frames(radiances[1], 5), _params(cams, THIN)
    )
    for flatness, diameters in (thick, thin):
        assert flatness < STATION_FLATNESS_MM
        assert abs(diameters.mean()) < 0.01 and np.abs(diameters).max() < 0.02
    assert unmodelled[1].mean() < -0.025 and unmodelled[1].max() < -0.02


def test_a_chamfer_narrower_than_the_blur_is_read_with_the_top_rim(cell) -> None:
    """A 0.1 mm chamfer (0.4 px here) is one step with the top rim: read at its middle, moved
    out by half its width; the top rims' diameters come out within their u."""
    cams, _, _, others, _ = cell
    frames = _frames(others["chamfered"], 8)
    values = {f.name: f for f in _run(cell, {1: frames}, _params(cams, CHAMFERED)).features}
    diameters = [values[f"hole_{h}.diameter"] for h in ("02", "03", "04", "08", "09", "10")]
    errors = np.array([d.value - hole_plate.HOLE_DIAMETER for d in diameters])
    assert abs(errors.mean()) < 0.015
    assert all(abs(e) < 3 * d.uncertainty for e, d in zip(errors, diameters, strict=True))


def test_residuals_beyond_the_stated_u_inflate_it(cell) -> None:
    """A 2 mm plate measured as if thin: each camera fits its holes' far sides at the bores'
    bottom rims, so the two cameras' radii of a hole disagree by more than their stated u
    allows, and every position and diameter says so, with its u inflated."""
    cams, _, radiances, _, _ = cell
    frames = {k: _frames(r, 100 + k) for k, r in radiances.items()}
    values = {f.name: f for f in _run(cell, frames, _params(cams, THIN)).features}
    for name in ("hole_05.position", "hole_05.diameter"):
        details = values[name].details
        assert details["u_inflation"] > 1.5
        assert "hole radii" in details["warning"] and "u inflated" in details["warning"]
    # the same plate with its thickness: the views agree far better (what they still
    # disagree by at quarter scale is the calibration's and the rims' systematic share)
    good = {f.name: f for f in _run(cell, frames).features}
    inflation = good["hole_05.position"].details.get("u_inflation", 1.0)
    assert inflation < values["hole_05.position"].details["u_inflation"] / 1.3


def test_repeated_captures_agree(cell) -> None:
    _, _, radiances, _, _ = cell
    runs = [
        _positions(_run(cell, {k: _frames(r, 200 + 10 * n + k) for k, r in radiances.items()}))
        for n in range(4)
    ]
    stacked = np.array([[run[h] for h in sorted(run)] for run in runs])  # (4, 12, 3)
    deviation = np.linalg.norm(stacked - stacked.mean(axis=0), axis=2)
    # paper: under 0.03 mm; the 0.01 mm holds at full scale (bench holes), and a
    # quarter-scale pixel is 4x larger (the least covered rim, hole 12, spreads most)
    assert deviation.max() < 0.04 and np.median(deviation) < 0.01


def test_nicks_burrs_and_stains_move_centres_within_their_u(cell) -> None:
    """Flaws (nicks in the top rims, exit burrs at the bottom, stains beside the holes) are
    rejected or stay within what each hole states: a flaw that takes an arc out of a rim
    leaves its hole less certain, and it says so."""
    _, _, radiances, others, _ = cell
    result = _run(cell, {1: _frames(radiances[1], 7)})
    flawed = _positions(result)
    clean = _positions(_run(cell, {1: _frames(others["clean"], 7)}))
    assert len(flawed) == len(clean) == 8
    values = {f.name: f for f in result.features}
    for h in clean:
        u = np.linalg.norm([values[f"hole_{h}.{a}"].uncertainty for a in "xyz"])
        assert np.linalg.norm(flawed[h] - clean[h]) < min(3 * u, 0.04), h


def test_a_failing_station_keeps_the_others(cell) -> None:
    cams, _, radiances, _, _ = cell
    frames = {k: _frames(r, 300 + k) for k, r in radiances.items()}
    # occlude hole 06 (seen by station 2 only) in the left frame
    frames[2]["left"] = hole_plate.cover_hole(frames[2]["left"], cams[0], 2, 5, turn_deg=0.5)
    result = _run(cell, frames)
    values = {f.name: f for f in result.features}
    s2 = values["station_2.holes"]
    assert s2.value == 5 and s2.details["status"] == "incomplete" and "06" in s2.details["error"]
    assert values["hole_06.position"].value is None
    assert "hole 06 was in view of both cameras at station 2 but not found" in str(
        values["hole_06.position"].not_measured
    )
    assert values["hole_12.position"].value is not None
    # stations 0 and 2 share no hole: station 2 cannot be stitched, station 0 is kept
    result = _run(cell, {0: frames[0], 2: frames[2]})
    values = {f.name: f for f in result.features}
    assert values["station_0.holes"].value == 6
    assert values["station_2.holes"].value == 0
    assert "shares 0 hole(s)" in values["station_2.holes"].details["error"]
    assert values["hole_01.position"].value is not None
    assert "station 2" in str(values["hole_12.position"].not_measured)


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
