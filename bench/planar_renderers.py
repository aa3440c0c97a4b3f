"""Paper 001's backlit cell on two renderers, side by side: the calibration (intrinsics from
chessboard views, the reference plane from a translucent board on the backlight), gauge
blocks on the backlight and on the 2.90 mm glass slide, a perfect cylinder and perfect
block edges (form), and the coverage of the stated uncertainty.

- own renderer (measurement.synthetic.render): the paper's lens with its distortion; the
  slide only raises the block;
- Mitsuba 3 (measurement.synthetic.pathtraced): the same cell path traced, a
  distortion-free lens, steel parts that mirror the backlight on their sides, a glass slide
  that refracts it. Renders are kept in data/bench-cache/.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bench.cache import cached_radiance
from measurement.calibration.session import Shot, run_session
from measurement.camera import Calibration
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.planar.recipe import AnnulusRegion, Measurement, PlanarGaugeParams
from measurement.synthetic import pathtraced
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import gauging
from measurement.synthetic.render import Radiance, render_radiance
from measurement.synthetic.targets import board_scene, random_board_pose
from measurement.tolerance import Tolerance, judge

SENSOR = gauging.SENSOR
PIPE = get_pipeline("planar_gauge")
SLIDE_MM = 2.90
SLIDE_SIZE = (76.0, 26.0)  # a microscope slide
LENGTHS = (40.0, 50.0, 60.0, 70.0, 80.0)
FORM_TOLERANCE_MM = 0.02  # a perfect part's roundness and straightness must conform to it
SPP = 16
GAP_MM = 0.005


@dataclass
class Renderer:
    """What one renderer draws of the cell, as radiance (the camera is part of it)."""

    name: str
    cam: gauging.RigCamera
    board: Callable[[np.ndarray, np.ndarray], Radiance]
    reference: Callable[[], tuple[Radiance, dict]]
    block: Callable[[gauging.GaugeBlock], Radiance]
    cylinder: Callable[[tuple[float, float]], Radiance]


def own(scale: float) -> Renderer:
    cam = gauging.camera(scale)
    target = gauging.CALIBRATION_TARGET

    def reference() -> tuple[Radiance, dict]:
        scene, truth = gauging.reference_plane_setup(cam)
        return render_radiance(scene, cam), truth

    return Renderer(
        "own renderer",
        cam,
        lambda R, t: render_radiance(board_scene(target, R, t), cam),
        reference,
        lambda b: render_radiance(gauging.gauge_block_scene(b), cam),
        lambda c: render_radiance(gauging.cylinder_scene(centre_mm=c), cam),
    )


def mitsuba(scale: float) -> Renderer:
    mi = pathtraced.load()
    cam = pathtraced.undistorted(gauging.camera(scale))
    target = gauging.CALIBRATION_TARGET
    extent = (-150.0, 150.0, -120.0, 120.0)

    def render(name: str, key: dict, shapes: Callable[[], dict]) -> Radiance:
        full = {"name": f"mitsuba-{name}", "scale": scale, "spp": SPP, "cam": cam, **key}
        return cached_radiance(full, lambda: pathtraced.render(mi, shapes(), cam, SPP))

    def board(R: np.ndarray, t: np.ndarray) -> Radiance:
        shapes = lambda: pathtraced.board_shapes(mi, [pathtraced.Board(target, R, t)], cam)  # noqa: E731
        return render("gauge-board", {"R": R, "t": t}, shapes)

    def reference() -> tuple[Radiance, dict]:
        _, truth = gauging.reference_plane_setup(cam)
        R, t = np.array(truth["R_world_board"]), np.array(truth["t_world_board"])
        shapes = lambda: {  # noqa: E731
            **pathtraced.backlit_cell(mi, extent, ambient=0.04),
            "board": pathtraced.backlit_board(mi, pathtraced.Board(target, R, t)),
        }
        return render("gauge-reference", {"R": R, "t": t}, shapes), truth

    def block(b: gauging.GaugeBlock) -> Radiance:
        w, h = gauging.GAUGE_BLOCK_SECTION
        R = gauging._rot_z(b.angle)

        def shapes() -> dict:
            out = {
                **pathtraced.backlit_cell(mi, extent, ambient=0.04),
                "block": pathtraced.gauge_block(
                    mi,
                    (b.length_mm / 2, w / 2, h / 2),
                    R,
                    np.array([b.x_mm, b.y_mm, b.slide_mm + h / 2]),
                ),
            }
            if b.slide_mm > 0:
                # a hair above the backlight: faces that coincide leave rays caught between
                lifted = np.array([b.x_mm, b.y_mm, b.slide_mm / 2 + GAP_MM])
                out["slide"] = pathtraced.glass_slide(
                    mi, (*SLIDE_SIZE, b.slide_mm - 2 * GAP_MM), R, lifted
                )
            return out

        return render("gauge-block", {"block": b, "gap": GAP_MM}, shapes)

    def cylinder(c: tuple[float, float]) -> Radiance:
        shapes = lambda: {  # noqa: E731
            **pathtraced.backlit_cell(mi, extent, ambient=0.04),
            **pathtraced.steel_cylinder(mi, 18.0, 14.41, c),
        }
        return render("gauge-cylinder", {"centre": c}, shapes)

    return Renderer("Mitsuba 3", cam, board, reference, block, cylinder)


@dataclass
class Figures:
    calibration: str
    block_mean: float
    block_3sigma: float
    block_within_2u: float
    block_z_rms: float
    straightness: tuple[float, float, float]  # mean value, mean u, share conforming
    roundness: tuple[float, float, float]
    radius_error: float


def _calibrate(r: Renderer, views: int, rng: np.random.Generator) -> tuple[Calibration, dict, str]:
    target = gauging.CALIBRATION_TARGET
    shots = [
        Shot(
            f"v{k}",
            f"view{k:02d}",
            exposure(r.board(*random_board_pose(target, [r.cam], rng)), SENSOR, rng),
        )
        for k in range(views)
    ]
    reference, truth = r.reference()
    shots.append(Shot("ref", "ref", exposure(reference, SENSOR, rng)))
    size = {"c1": (r.cam.intrinsics.width, r.cam.intrinsics.height)}
    result = run_session(
        {"c1": shots}, target, "pinhole", "reference_plane", size, lambda f, s: None
    )
    cal = Calibration({"c1": result.cameras["c1"].calibration.intrinsics}, result.reference_planes)
    K, K0 = cal.cameras["c1"].camera_matrix, r.cam.intrinsics.camera_matrix
    std = result.cameras["c1"].calibration.std
    text = (
        f"f {(K[0, 0] / K0[0, 0] - 1) * 1e6:+.0f} ppm "
        f"({(K[0, 0] - K0[0, 0]) / std['fx']:+.1f} sigma), "
        f"cx {K[0, 2] - K0[0, 2]:+.2f} px ({(K[0, 2] - K0[0, 2]) / std['cx']:+.1f} sigma), "
        f"cy {K[1, 2] - K0[1, 2]:+.2f} px ({(K[1, 2] - K0[1, 2]) / std['cy']:+.1f} sigma)"
    )
    return cal, truth, text


def _block(length: float, slide: float, rng: np.random.Generator) -> gauging.GaugeBlock:
    """Within 12 mm of the point below the camera, at any angle (the camera axis between the
    end faces of even a 40 mm block)."""
    foot = gauging.camera().t_world_cam[:2]
    rr, phi = 12.0 * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    x, y = foot + rr * np.array([np.cos(phi), np.sin(phi)])
    return gauging.GaugeBlock(length, x, y, rng.uniform(0, np.pi), slide)


def evaluate(r: Renderer, views: int, poses: int, seed: int) -> Figures:
    rng = np.random.default_rng(seed)
    cal, truth, text = _calibrate(r, views, rng)
    errors, us, straight = [], [], []
    tolerance = Tolerance(0.0, None, FORM_TOLERANCE_MM, natural_bound=0.0)
    for k in range(poses):
        for slide in (0.0, SLIDE_MM):
            block = _block(LENGTHS[k % len(LENGTHS)], slide, rng)
            params = gauging.block_recipe(block, truth)
            images = [InputImage.of("c1", "f", exposure(r.block(block), SENSOR, rng))]
            res = {f.name: f for f in PIPE.run(images, cal, params, lambda f, s: None).features}
            errors.append(res["length"].value - block.length_mm)
            us.append(res["length"].uncertainty)
            form = res["flatness_left"]
            straight.append(
                (
                    form.value,
                    form.uncertainty,
                    judge(form.value, form.uncertainty, tolerance).decision == "conforms",
                )
            )
    round_, radius = [], []
    for _ in range(max(2, poses // 3)):
        c = (float(rng.uniform(-10, 10)), float(rng.uniform(-10, 10)))
        centre = gauging.plane_frame_mm(truth, np.array([[*c, 14.41]]))[0]
        params = PlanarGaugeParams(
            regions=(AnnulusRegion("rim", tuple(centre), radius_mm=18.0, band_mm=2.0),),
            measurements=(
                Measurement("radius", "radius", ("rim",)),
                Measurement("roundness", "roundness", ("rim",)),
            ),
            part_height_mm=14.41,
        )
        images = [InputImage.of("c1", "f", exposure(r.cylinder(c), SENSOR, rng))]
        res = {f.name: f for f in PIPE.run(images, cal, params, lambda f, s: None).features}
        radius.append(res["radius"].value - 18.0)
        f = res["roundness"]
        round_.append(
            (
                f.value,
                f.uncertainty,
                judge(f.value, f.uncertainty, tolerance).decision == "conforms",
            )
        )
    e, u = np.array(errors), np.array(us)
    return Figures(
        calibration=text,
        block_mean=float(e.mean()),
        block_3sigma=float(3 * e.std()),
        block_within_2u=float(np.mean(np.abs(e) <= 2 * u)),
        block_z_rms=float(np.sqrt(np.mean((e / u) ** 2))),
        straightness=tuple(np.mean(np.array(straight), axis=0)),  # type: ignore[arg-type]
        roundness=tuple(np.mean(np.array(round_), axis=0)),  # type: ignore[arg-type]
        radius_error=float(np.mean(radius)),
    )


def table(scale: float, views: int, poses: int) -> None:
    renderers = [own(scale)]
    try:
        renderers.append(mitsuba(scale))
    except ImportError as exc:
        print(f"(Mitsuba not installed, second renderer skipped: {exc})")
    figures = [evaluate(r, views, poses, 2027) for r in renderers]
    names = [r.name for r in renderers]
    print(
        f"\nThe backlit cell on two renderers ({2 * poses} blocks, calibrated from {views} "
        "views each)"
    )
    print(f"{'':40}" + "".join(f"{n:>16}" for n in names) + f"{'goal':>14}{'paper':>9}")

    def row(label: str, values: list[str], goal: str, paper: str = "-") -> None:
        print(f"{label:40}" + "".join(f"{v:>16}" for v in values) + f"{goal:>14}{paper:>9}")

    row(
        "block length, mean error mm",
        [f"{f.block_mean:+.4f}" for f in figures],
        "|.| <= 0.003",
        "0.008",
    )
    row("block length, 3 sigma mm", [f"{f.block_3sigma:.4f}" for f in figures], "-", "0.019")
    row("  within 2u", [f"{f.block_within_2u:.0%}" for f in figures], "90-98 %")
    row("  error / u, RMS", [f"{f.block_z_rms:.2f}" for f in figures], "~1")
    row("perfect edge straightness, mm", [f"{f.straightness[0]:.4f}" for f in figures], "-")
    row("  its u, mm", [f"{f.straightness[1]:.4f}" for f in figures], "-")
    row(
        f"  conforms to {FORM_TOLERANCE_MM} mm",
        [f"{f.straightness[2]:.0%}" for f in figures],
        "100 %",
    )
    row("perfect cylinder roundness, mm", [f"{f.roundness[0]:.4f}" for f in figures], "-")
    row("  its u, mm", [f"{f.roundness[1]:.4f}" for f in figures], "-")
    row(
        f"  conforms to {FORM_TOLERANCE_MM} mm", [f"{f.roundness[2]:.0%}" for f in figures], "100 %"
    )
    row(
        "cylinder radius, mean error mm",
        [f"{f.radius_error:+.4f}" for f in figures],
        "<= 0.004",
        "-0.009",
    )
    for r, f in zip(renderers, figures, strict=True):
        print(f"  {r.name}: calibration against truth: {f.calibration}")
