"""planar_gauge on the rendered paper-001 cell: gauge blocks and a cylinder against truth."""

import cv2
import numpy as np
import pytest

from app.services.recipes import InvalidParams, validate_params
from bench.planar import build_cell, coverage_runs
from measurement.drawing import MIN_WIDTH_PX, feature_text
from measurement.errors import InvalidInput, PatternNotFound
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.planar.edges import EDGE_SYSTEMATIC_PX
from measurement.planar.recipe import AnnulusRegion, Measurement, PlanarGaugeParams, RectangleRegion
from measurement.synthetic.capture import exposure, shoot
from measurement.synthetic.cells import gauging
from measurement.synthetic.render import render_radiance
from measurement.tolerance import Tolerance, judge

SENSOR = gauging.SENSOR
PIPE = get_pipeline("planar_gauge")


def _measure(block, cam, calibration, reference_truth, rng, frames=1):
    scene = gauging.gauge_block_scene(block)
    images = [
        InputImage.of("c1", f"f{k}", shoot(scene, [cam], SENSOR, rng)[0]["c1"])
        for k in range(frames)
    ]
    res = PIPE.run(
        images, calibration, gauging.block_recipe(block, reference_truth), lambda f, s: None
    )
    return {f.name: f for f in res.features}, res


@pytest.fixture(scope="module")
def cell():
    cam = gauging.camera(0.5)
    _, truth = gauging.reference_plane_setup(cam)
    return cam, truth, gauging.true_calibration(cam, truth)


def test_gauge_block_length_with_the_exact_calibration(cell) -> None:
    cam, ref_truth, cal = cell
    rng = np.random.default_rng(5)
    errors, stated = [], []
    for length, slide in ((40.0, 0.0), (80.0, 2.9)):
        block = gauging.GaugeBlock(length, 4.0, -3.0, 0.35, slide)
        f, res = _measure(block, cam, cal, ref_truth, rng)
        errors.append(f["length"].value - length)
        stated.append(f["length"].uncertainty)
        square = f["squareness"]
        assert abs(square.value - 90.0) < min(4 * square.uncertainty, 0.05)
        # a perfect edge: the filtered peak-to-valley is noise, whose share comes off
        form = f["flatness_left"]
        assert form.details["form_filtered_pv"] > form.details["form_noise_pv"] / 3 > 0
        assert form.value < 2 * form.uncertainty
        assert f["length"].details["edge_points"] > 100
        assert f["length"].details["uncertainty_scope"].startswith("edge fits and part height")
    # 0.24 mm pixels: the paper's 0.008 mm is 1/30 px here; the pipeline does much better
    assert np.abs(errors).max() < 0.003, errors
    assert np.all(np.abs(errors) < 4 * np.array(stated)), (errors, stated)
    # the overlay is enlarged to be read on the job page, its legend from the features
    overlay = res.overlays[0].image
    assert overlay.ndim == 3 and overlay.shape[1] >= MIN_WIDTH_PX
    assert feature_text(f["length"]).startswith(f"length = {f['length'].value:.4f} mm")
    # the 3D view's slider exaggerates each edge's form: sampled points off their fit
    assert res.scene is not None and len(res.scene.deviations) >= 3 * 6
    off = [np.linalg.norm(d.measured - d.nominal) for d in res.scene.deviations]
    assert 0 < max(off) < 0.05
    assert set(res.stage_ms) == {"stack", "edges", "fit", "repeat", "uncertainty", "overlay"}


def test_stacking_frames_lowers_the_spread(cell) -> None:
    cam, ref_truth, cal = cell
    block = gauging.GaugeBlock(60.0, 0.0, 2.0, -0.2)
    one = _measure(block, cam, cal, ref_truth, np.random.default_rng(6))[0]["length"]
    four = _measure(block, cam, cal, ref_truth, np.random.default_rng(7), frames=4)[0]["length"]
    assert four.details["frames"] == 4
    # the stated systematic edge term stays; the rest (noise, and per-point errors of the
    # renderer and the interpolation that stacking does not average) falls
    mm_per_px = (cam.t_world_cam[2] - 9.0) / cam.intrinsics.camera_matrix[0, 0]
    floor2 = 2 * (EDGE_SYSTEMATIC_PX * mm_per_px) ** 2
    rest_one = np.sqrt(one.details["u_fit"] ** 2 - floor2)
    rest_four = np.sqrt(four.details["u_fit"] ** 2 - floor2)
    assert rest_four < 0.8 * rest_one, (rest_four, rest_one)
    assert abs(four.value - 60.0) < abs(one.value - 60.0) + 0.001


def test_frames_that_disagree_inflate_the_stated_u(cell) -> None:
    """The stack's two halves (even, odd frames) check the fits' u: still frames agree with
    it; frames that breathe (a scale jitter of 2e-4 from frame to frame, as a lens warming
    up) disagree far beyond it, and the length's u grows to what they show, with a warning."""
    cam, ref_truth, cal = cell
    block = gauging.GaugeBlock(60.0, 1.0, 2.0, 0.3)
    params = gauging.block_recipe(block, ref_truth)
    radiance = render_radiance(gauging.gauge_block_scene(block), cam)
    rng = np.random.default_rng(12)
    still = [exposure(radiance, SENSOR, rng) for _ in range(6)]
    h, w = still[0].shape
    breathing = []
    for k, frame in enumerate(still):
        scale = 1 + 2e-4 * (-1) ** k
        M = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), 0.0, scale)
        breathing.append(cv2.warpAffine(frame, M, (w, h), flags=cv2.INTER_LINEAR))
    results = []
    for frames in (still, breathing):
        images = [InputImage.of("c1", f"f{k}", f) for k, f in enumerate(frames)]
        res = PIPE.run(images, cal, params, lambda f, s: None)
        results.append({f.name: f for f in res.features}["length"])
    calm, shaken = results
    assert calm.details["repeat_birge_ratio"] < 2.5 and "u_inflation" not in calm.details
    assert shaken.details["u_inflation"] > 3
    assert "two halves" in shaken.details["warning"]
    assert shaken.uncertainty > 2 * calm.uncertainty


def test_cylinder_diameter(cell) -> None:
    cam, ref_truth, cal = cell
    rng = np.random.default_rng(8)
    frames, _ = shoot(gauging.cylinder_scene(centre_mm=(5.0, -4.0)), [cam], SENSOR, rng)
    centre = gauging.plane_frame_mm(ref_truth, np.array([[5.0, -4.0, 14.41]]))[0]
    params = PlanarGaugeParams(
        regions=(AnnulusRegion("rim", tuple(centre), radius_mm=18.0, band_mm=2.0),),
        measurements=(
            Measurement("diameter", "diameter", ("rim",)),
            Measurement("roundness", "roundness", ("rim",)),
        ),
        part_height_mm=14.41,
    )
    res = PIPE.run([InputImage.of("c1", "cyl", frames["c1"])], cal, params, lambda f, s: None)
    f = {x.name: x for x in res.features}
    assert f["diameter"].value == pytest.approx(36.0, abs=0.004)
    # a perfect cylinder's roundness conforms to 0.02 mm (1/12 px here; one-sided: zero is
    # the best it can be, no limit): the noise's share of the peak-to-valley comes off
    roundness = f["roundness"]
    tolerance = Tolerance(0.0, None, 0.02, natural_bound=0.0)
    assert judge(roundness.value, roundness.uncertainty, tolerance).decision == "conforms"
    assert roundness.value < roundness.details["form_filtered_pv"]
    assert roundness.value < 2 * roundness.uncertainty


def test_a_cylinder_off_the_axis_warns_of_its_side_wall(cell) -> None:
    cam, ref_truth, cal = cell
    frames, _ = shoot(
        gauging.cylinder_scene(centre_mm=(30.0, 0.0)), [cam], SENSOR, np.random.default_rng(3)
    )
    centre = gauging.plane_frame_mm(ref_truth, np.array([[30.0, 0.0, 14.41]]))[0]
    params = PlanarGaugeParams(
        regions=(AnnulusRegion("rim", tuple(centre), radius_mm=18.0, band_mm=2.0),),
        measurements=(Measurement("diameter", "diameter", ("rim",)),),
        part_height_mm=14.41,
    )
    res = PIPE.run([InputImage.of("c1", "cyl", frames["c1"])], cal, params, lambda f, s: None)
    assert "cylinder's side wall is seen" in res.features[0].details["warning"]


def test_calibrated_from_rendered_boards() -> None:
    """The whole chain at half resolution: calibration from 8 rendered chessboard views and
    the reference view, then a 70 mm block; the stated uncertainty includes the calibration."""
    rng = np.random.default_rng(9)
    cell = build_cell(0.5, 8, rng)
    cal, _ = cell.calibrate(rng)
    cam = cell.cam

    block = gauging.GaugeBlock(70.0, -3.0, 5.0, 1.1, 2.9)
    f = _measure(block, cam, cal, cell.reference_truth, rng)[0]["length"]
    assert f.details["uncertainty_scope"].startswith("edge fits, calibration covariance")
    assert f.details["u_calibration"] > 0
    assert abs(f.value - 70.0) < 0.008
    assert abs(f.value - 70.0) < 4 * f.uncertainty


def test_regions_without_an_edge_and_bad_recipes(cell) -> None:
    cam, ref_truth, cal = cell
    block = gauging.GaugeBlock(50.0)
    params = gauging.block_recipe(block, ref_truth)
    moved = PlanarGaugeParams(
        regions=(*params.regions[:2], RectangleRegion("side", (500.0, 500.0), (5.0, 2.0))),
        measurements=params.measurements,
        part_height_mm=9.0,
    )
    frames, _ = shoot(gauging.gauge_block_scene(block), [cam], SENSOR, np.random.default_rng(1))
    with pytest.raises(PatternNotFound, match="region 'side' holds 0 edge pixels"):
        PIPE.run([InputImage.of("c1", "x", frames["c1"])], cal, moved, lambda f, s: None)
    with pytest.raises(InvalidInput, match="unknown regions"):
        PlanarGaugeParams(
            regions=params.regions, measurements=(Measurement("x", "distance", ("left", "nope")),)
        )
    with pytest.raises(InvalidInput, match="angle needs"):
        PlanarGaugeParams(
            regions=(
                AnnulusRegion("c", (0.0, 0.0), radius_mm=5.0, band_mm=1.0),
                *params.regions,
            ),
            measurements=(Measurement("x", "angle", ("c", "left")),),
        )


@pytest.mark.parametrize(
    ("region", "says"),
    [
        ({"shape": "rectangle"}, "regions.0.size_mm: Field required"),
        ({"shape": "annulus", "radius_mm": 5}, "regions.0.band_mm: Field required"),
        ({"shape": "blob"}, "regions.0.shape: Input should be 'rectangle' or 'annulus'"),
        (
            {"shape": "annulus", "radius_mm": 5, "band_mm": 6},
            "band_mm must be below radius_mm",
        ),
    ],
)
def test_a_bad_region_is_told_for_the_shape_it_names(region: dict, says: str) -> None:
    params = {
        "regions": [{"name": "r", "centre_mm": [0, 0], **region}],
        "measurements": [{"feature": "d", "kind": "diameter", "regions": ["r"]}],
    }
    with pytest.raises(InvalidParams) as err:
        validate_params(PIPE, params)
    assert says in str(err.value)
    assert "RectangleRegion" not in str(err.value) and "at least 1 item" not in str(err.value)


def test_stated_uncertainty_covers_the_error() -> None:
    """Issue 5's coverage check, small: 3 calibrations from new rendered boards x 6 blocks on
    slides of uncertain thickness, at a quarter of the resolution (bench planar runs 200)."""
    z = coverage_runs(0.25, 6, 3, 6, np.random.default_rng(21))
    assert 0.5 < np.sqrt(np.mean(z**2)) < 2.5, z
    assert np.mean(np.abs(z) <= 2) >= 0.75, z
    assert np.sort(np.abs(z))[-4] < 3, z


def test_a_recipe_stored_before_regions_were_a_union_still_loads() -> None:
    """Regions used to be one type with every field, the unused ones null."""
    stored = {
        "regions": [
            {"name": "r", "shape": "rectangle", "centre_mm": [0, 0], "size_mm": [5, 2],
             "angle_deg": 10.0, "radius_mm": None, "band_mm": None},
            {"name": "c", "shape": "annulus", "centre_mm": [1, 2], "size_mm": None,
             "angle_deg": 0.0, "radius_mm": 5, "band_mm": 1},
        ],
        "measurements": [{"feature": "d", "kind": "diameter", "regions": ["c"]}],
    }  # fmt: skip
    rect, ring = validate_params(PIPE, stored).regions
    assert rect == RectangleRegion("r", (0.0, 0.0), (5.0, 2.0), 10.0)
    assert ring == AnnulusRegion("c", (1.0, 2.0), radius_mm=5.0, band_mm=1.0)


def test_an_image_without_a_part_says_so() -> None:
    from measurement.planar.edges import contour_pixels

    rng = np.random.default_rng(0)
    backlight = rng.normal(230.0, 2.0, (120, 160))
    with pytest.raises(PatternNotFound, match="no part found in the image"):
        contour_pixels(backlight)
    part = backlight.copy()
    part[40:80, 50:110] -= 200.0  # a dark part on it, its edges found
    px, _ = contour_pixels(part)
    assert len(px) > 100
