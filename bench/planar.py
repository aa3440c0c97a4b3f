"""planar_gauge on the rendered paper-001 cell against exact truth (issue 5).

The calibration is computed from rendered chessboards, never copied from the truth. Then:
gauge blocks of 40-80 mm in 10 random poses each, on the backlight and on the 2.90 mm slide;
the 18 mm cylinder; a still 70 mm block stacked over 1, 4 and 9 frames; and the coverage of
the stated uncertainty over randomised runs (each with its own calibration noise, image noise
and slide thickness). Every scene is rendered once; frames are new exposures of it.
"""

import time
from dataclasses import dataclass

import numpy as np

from bench import planar_renderers
from measurement.calibration.session import Shot, run_session
from measurement.camera import Calibration
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage, PipelineResult
from measurement.planar.edges import EDGE_SYSTEMATIC_PX, locate_edges
from measurement.planar.recipe import AnnulusRegion, Measurement, PlanarGaugeParams
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import gauging
from measurement.synthetic.render import Radiance, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import board_scene, random_board_pose

SENSOR = gauging.SENSOR
LENGTHS = (40.0, 50.0, 60.0, 70.0, 80.0)
SLIDE_MM, SLIDE_STD_MM = 2.90, 0.01  # the paper's glass slide, thickness known to 0.01 mm
PAPER = {  # Table 2, sequences 1 and 2: mean measured, 3 sigma (mm)
    40.0: ((39.998, 0.01), (39.995, 0.005)),
    50.0: ((49.997, 0.009), (49.995, 0.009)),
    60.0: ((59.992, 0.006), (59.997, 0.006)),
    70.0: ((69.998, 0.019), (70.000, 0.006)),
    80.0: ((80.000, 0.012), (80.006, 0.008)),
}
PAPER_MS = 43.08  # paper 001: mean time of one gauge-block measurement, C++
PIPE = get_pipeline("planar_gauge")


def _cached(scene: Scene, cam: gauging.RigCamera) -> Radiance:
    rad = render_radiance(scene, cam)
    return Radiance(rad.image.astype(np.float32), rad.depth[:0])


@dataclass
class Cell:
    cam: gauging.RigCamera
    views: list[Radiance]
    reference: Radiance
    reference_truth: dict

    def calibrate(self, rng: np.random.Generator) -> tuple[Calibration, object]:
        """A reference-plane calibration from fresh exposures of the cached board views."""
        shots = [
            Shot(f"v{k}", f"view{k:02d}", exposure(v, SENSOR, rng))
            for k, v in enumerate(self.views)
        ]
        shots.append(Shot("ref", "ref", exposure(self.reference, SENSOR, rng)))
        size = {"c1": (self.cam.intrinsics.width, self.cam.intrinsics.height)}
        result = run_session(
            {"c1": shots},
            gauging.CALIBRATION_TARGET,
            "pinhole",
            "reference_plane",
            size,
            lambda f, s: None,
        )
        cal = Calibration(
            {"c1": result.cameras["c1"].calibration.intrinsics}, result.reference_planes
        )
        return cal, result


def build_cell(scale: float, n_views: int, rng: np.random.Generator, moved: bool = False) -> Cell:
    """The cell's camera with ``n_views`` rendered board views and a reference view (centred
    under the camera, or with ``moved`` laid anywhere within 10 mm and 20 degrees of that)."""
    cam = gauging.camera(scale)
    target = gauging.CALIBRATION_TARGET
    views = [
        _cached(board_scene(target, *random_board_pose(target, [cam], rng)), cam)
        for _ in range(n_views)
    ]
    place = (
        {"centre_mm": tuple(rng.uniform(-10, 10, 2)), "angle": rng.uniform(-0.35, 0.35)}
        if moved
        else {}
    )
    scene, truth = gauging.reference_plane_setup(cam, **place)
    return Cell(cam, views, _cached(scene, cam), truth)


def random_block(length: float, slide: float, rng: np.random.Generator) -> gauging.GaugeBlock:
    """A pose within 12 mm of the point below the camera, at any angle: the camera axis stays
    between the end faces of even a 40 mm block (paper 001's principal-point rule)."""
    foot = gauging.camera().t_world_cam[:2]
    r, phi = 12.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    x, y = foot + r * np.array([np.cos(phi), np.sin(phi)])
    return gauging.GaugeBlock(length, x, y, rng.uniform(0, np.pi), slide)


def measure(
    radiance: Radiance,
    params: PlanarGaugeParams,
    cal: Calibration,
    rng: np.random.Generator,
    frames: int = 1,
) -> tuple[PipelineResult, float]:
    images = [InputImage.of("c1", f"f{k}", exposure(radiance, SENSOR, rng)) for k in range(frames)]
    t0 = time.perf_counter()
    res = PIPE.run(images, cal, params, lambda f, s: None)
    return res, (time.perf_counter() - t0) * 1e3


def _value(res: PipelineResult, name: str) -> tuple[float, float]:
    f = next(x for x in res.features if x.name == name)
    return f.value, f.uncertainty or 0.0


def calibration_table(cell: Cell, cal: Calibration, result) -> None:
    true_K = cell.cam.intrinsics.camera_matrix
    K = cal.cameras["c1"].camera_matrix
    std = result.cameras["c1"].calibration.std
    print("Calibration from rendered chessboards (11 x 8, 15 mm), 1 reference view")
    print(
        f"  views used {len(result.cameras['c1'].calibration.views)}, RMS "
        f"{result.cameras['c1'].calibration.rms:.3f} px, verdict {result.verdict}"
    )
    print(
        f"  focal length error {(K[0, 0] / true_K[0, 0] - 1) * 100:+.4f} % "
        f"(std {std['fx'] / K[0, 0] * 100:.4f} %)"
    )
    print(
        f"  principal point error {K[0, 2] - true_K[0, 2]:+.2f}, {K[1, 2] - true_K[1, 2]:+.2f} px "
        f"(std {std['cx']:.2f}, {std['cy']:.2f})"
    )
    print(f"  reference view RMS {result.reference_rms['c1']:.3f} px\n")


def block_table(cell: Cell, cal: Calibration, poses: int, rng: np.random.Generator) -> None:
    """Gauge blocks in ``poses`` poses each, on the backlight and on the slide."""
    print(f"Gauge blocks, {poses} poses each; error = measured - true length (mm)")
    print(
        f"{'block':>5} {'slide':>6} {'mean err':>9} {'3 sigma':>8} {'mean u':>8} {'|err|<2u':>8}"
        f" | {'paper err':>9} {'3 sigma':>8}"
    )
    ms, stages = [], []
    worst_mean, worst_3s = 0.0, 0.0
    for length in LENGTHS:
        for seq, slide in enumerate((0.0, SLIDE_MM)):
            errs, us = [], []
            for _ in range(poses):
                block = random_block(length, slide, rng)
                rad = _cached(gauging.gauge_block_scene(block), cell.cam)
                params = gauging.block_recipe(block, cell.reference_truth)
                res, t = measure(rad, params, cal, rng)
                v, u = _value(res, "length")
                errs.append(v - length)
                us.append(u)
                ms.append(t)
                stages.append(res.stage_ms)
            e, u = np.array(errs), np.array(us)
            worst_mean, worst_3s = max(worst_mean, abs(e.mean())), max(worst_3s, 3 * e.std())
            paper_mean, paper_3s = PAPER[length][seq]
            print(
                f"{length:5.0f} {slide:6.2f} {e.mean():+9.5f} {3 * e.std():8.5f} {u.mean():8.5f}"
                f" {np.mean(np.abs(e) < 2 * u) * 100:7.0f}% | {paper_mean - length:+9.3f}"
                f" {paper_3s:8.3f}"
            )
    print(
        f"worst |mean error| {worst_mean:.5f} mm (limit 0.003, paper 0.008); "
        f"worst 3 sigma {worst_3s:.5f} mm (limit 0.006, paper 0.019)"
    )
    per_stage = {k: np.median([s[k] for s in stages]) for k in stages[0]}
    print(
        f"ms per measurement (median, {cell.cam.intrinsics.width} x "
        f"{cell.cam.intrinsics.height}): {np.median(ms):.1f} ({np.median(ms) / PAPER_MS:.2f} x "
        f"the paper's {PAPER_MS} ms); " + ", ".join(f"{k} {v:.1f}" for k, v in per_stage.items())
    )
    print()


def cylinder_table(cell: Cell, cal: Calibration, poses: int, rng: np.random.Generator) -> None:
    print(f"Cylinder, radius 18 mm, height 14.41 mm, {poses} poses (mm)")
    errs, us = [], []
    for _ in range(poses):
        centre = (rng.uniform(-10, 10), rng.uniform(-10, 10))
        rad = _cached(gauging.cylinder_scene(centre_mm=centre), cell.cam)
        c = gauging.plane_frame_mm(cell.reference_truth, np.array([[*centre, 14.41]]))[0]
        params = PlanarGaugeParams(
            regions=(AnnulusRegion("rim", tuple(c), radius_mm=18.0, band_mm=2.0),),
            measurements=(Measurement("radius", "radius", ("rim",)),),
            part_height_mm=14.41,
        )
        v, u = _value(measure(rad, params, cal, rng)[0], "radius")
        errs.append(v - 18.0)
        us.append(u)
    e = np.array(errs)
    print(
        f"  radius error mean {e.mean():+.5f}, min {e.min():+.5f}, max {e.max():+.5f}; "
        f"mean u {np.mean(us):.5f} (limit 0.004; paper -0.009 against the CMM)\n"
    )


def stacking_table(cell: Cell, cal: Calibration, repeats: int, rng: np.random.Generator) -> None:
    block = gauging.GaugeBlock(70.0, 3.0, -2.0, 0.4)
    rad = _cached(gauging.gauge_block_scene(block), cell.cam)
    params = gauging.block_recipe(block, cell.reference_truth)
    print(
        f"Still 70 mm block, {repeats} repeats per stack depth (paper Table 1: 3 sigma 0.004 mm "
        "with 9 frames)"
    )
    print(f"{'frames':>6} {'3 sigma mm':>11} {'mean u_fit':>11}")
    for frames in (1, 4, 9):
        vals, ufit = [], []
        for _ in range(repeats):
            res, _ = measure(rad, params, cal, rng, frames)
            vals.append(_value(res, "length")[0])
            ufit.append(res.features[0].details["u_fit"])
        print(f"{frames:6d} {3 * np.std(vals):11.5f} {np.mean(ufit):11.5f}")
    print()


def coverage_runs(
    scale: float, n_views: int, calibrations: int, runs: int, rng: np.random.Generator
) -> np.ndarray:
    """(error / u) of ``calibrations`` x ``runs`` block lengths.

    Each calibration comes from newly posed, newly rendered boards and a newly laid reference
    board (so its systematic corner errors are drawn anew, as between real calibrations);
    blocks stand on slides whose true thickness is off the nominal by N(0, SLIDE_STD_MM),
    which the recipe states as the height's uncertainty; every frame has fresh image noise.
    """
    cam = gauging.camera(scale)
    blocks = []
    for k in range(runs):
        block = random_block(LENGTHS[k % len(LENGTHS)], SLIDE_MM + rng.normal(0, SLIDE_STD_MM), rng)
        blocks.append((_cached(gauging.gauge_block_scene(block), cam), block))
    z = []
    for _ in range(calibrations):
        cell = build_cell(scale, n_views, rng, moved=True)
        cal, _ = cell.calibrate(rng)
        for rad, block in blocks:
            truth = gauging.block_recipe(block, cell.reference_truth)
            params = PlanarGaugeParams(
                truth.regions,
                truth.measurements,
                part_height_mm=SLIDE_MM + gauging.GAUGE_BLOCK_SECTION[1],
                part_height_uncertainty_mm=SLIDE_STD_MM,
            )
            v, u = _value(measure(rad, params, cal, rng)[0], "length")
            z.append((v - block.length_mm) / u)
    return np.array(z)


def coverage_table(
    scale: float, n_views: int, calibrations: int, runs: int, rng: np.random.Generator
) -> None:
    z = coverage_runs(scale, n_views, calibrations, runs, rng)
    print(
        f"Uncertainty coverage over {len(z)} randomised runs ({calibrations} calibrations from "
        f"{n_views} new board views each, x {runs} blocks)"
    )
    print(
        f"  true length within the stated 2u: {np.mean(np.abs(z) <= 2) * 100:.1f} % (95 % "
        f"expected, 90-98 % accepted); RMS of error/u {np.sqrt(np.mean(z**2)):.2f} (1 expected)\n"
    )


def edge_offsets_px(scale: float, poses: int, rng: np.random.Generator) -> np.ndarray:
    """Noise-free renders of 60 mm blocks measured with the exact calibration: each end
    face's mean edge offset from the true edge (px, outwards positive), one per edge: what
    the pixel grid's phase and the edge model leave once noise is gone."""
    cam = gauging.camera(scale)
    _, truth = gauging.reference_plane_setup(cam)
    cal = gauging.true_calibration(cam, truth)
    quiet = SensorModel()
    mm_per_px = cam.t_world_cam[2] / cam.intrinsics.camera_matrix[0, 0]
    offsets = []
    for _ in range(poses):
        block = random_block(60.0, 0.0, rng)
        params = gauging.block_recipe(block, truth)
        frame = exposure(_cached(gauging.gauge_block_scene(block), cam), quiet, rng)
        edges = locate_edges(
            frame.astype(np.float64), params, cal.cameras["c1"], cal.reference_planes["c1"]
        )
        corners = gauging.plane_frame_mm(truth, block.corners())[4:]
        centre, axis = corners.mean(axis=0), corners[1] - corners[0]
        axis /= np.linalg.norm(axis)
        for name, sign in (("left", -1.0), ("right", 1.0)):
            line = edges[name].edge
            offsets.append((sign * (line.point - centre) @ axis - 30.0) / mm_per_px)
    return np.array(offsets)


def edge_systematic_table(scale: float, poses: int, rng: np.random.Generator) -> None:
    off = edge_offsets_px(scale, poses, rng)
    print(f"Edge offsets without noise ({len(off)} block end faces, random angles and phases)")
    print(
        f"  RMS {np.sqrt(np.mean(off**2)):.4f} px, mean {off.mean():+.4f} px, worst "
        f"{np.abs(off).max():.4f} px; planar_gauge states {EDGE_SYSTEMATIC_PX} px per edge\n"
    )


def main(quick: bool, part: str = "all") -> None:
    """part: "blocks" (calibration, edge offsets, gauge blocks), "others" (cylinder,
    stacking, coverage), "renderers" (the cell on both renderers, side by side) or "all";
    the parts run side by side on other cores."""
    scale, views = (0.5, 8) if quick else (1.0, 15)
    if part in ("all", "renderers"):
        planar_renderers.table(scale, views, 3 if quick else 10)
        if part == "renderers":
            return
    rng = np.random.default_rng(2026)
    t0 = time.perf_counter()
    cell = build_cell(scale, views, rng)
    cal, result = cell.calibrate(rng)
    print(f"(calibration views rendered and solved in {time.perf_counter() - t0:.0f} s)\n")
    calibration_table(cell, cal, result)
    if part in ("all", "blocks"):
        edge_systematic_table(0.5, 4 if quick else 16, rng)
        block_table(cell, cal, 2 if quick else 10, rng)
    if part in ("all", "others"):
        cylinder_table(cell, cal, 1 if quick else 5, rng)
        stacking_table(cell, cal, 5 if quick else 20, rng)
        # at half resolution: 110 more calibration renders at full size take too long here
        coverage_table(0.5, views if quick else 10, 3 if quick else 10, 5 if quick else 20, rng)
