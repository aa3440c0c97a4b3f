"""Named scenes for `cellgauge synth` and the demo: each yields (name, Capture) pairs."""

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.calibration.target import TargetKind, TargetSpec
from measurement.synthetic.cameras import RigCamera, SensorSpec, make_intrinsics
from measurement.synthetic.capture import Capture
from measurement.synthetic.cells import flange, gauging, hole_plate, room, spheres
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import calibration_views

CALIBRATION_SENSOR = SensorSpec(1280, 960, 3.75)


@dataclass(frozen=True)
class SynthOptions:
    seed: int = 0
    scale: float = 1.0  # sensor binning: 0.25 renders a quarter of the pixels per side
    views: int = 15
    cameras: int = 1
    target: TargetKind = "chessboard"
    poses: int = 5
    noise_sigma: float = 2.0
    blur_sigma: float = 0.8
    jpeg_quality: int | None = None

    def sensor(self) -> SensorModel:
        return SensorModel(noise_sigma_dn=self.noise_sigma, jpeg_quality=self.jpeg_quality)


def calibration_rig(
    n_cameras: int,
    scale: float = 1.0,
    baseline_mm: float = 120.0,
    fisheye: bool = False,
    psf_sigma_px: float = 0.8,
) -> list[RigCamera]:
    """1, 2 or 3+ cameras of 1280 x 960 with 8 mm lenses (2.7 mm Kannala-Brandt lenses, about
    110 degrees across, with ``fisheye``); world frame = camera c1 (or left).

    Further cameras sit ``baseline_mm`` apart on a circle around c1's optical axis, each
    turned 6 degrees towards the common working volume 0.6 m ahead.
    """
    if fisheye:
        intr = make_intrinsics(
            CALIBRATION_SENSOR,
            2.7,
            dist_coeffs=(0.03, -0.01, 0.004, -0.001),
            principal_offset_px=(6.0, -4.0),
            model="fisheye",
            scale=scale,
        )
    else:
        intr = make_intrinsics(
            CALIBRATION_SENSOR,
            8.0,
            dist_coeffs=(-0.12, 0.08, 0.0004, -0.0003, 0.0),
            principal_offset_px=(6.0, -4.0),
            scale=scale,
        )
    roles = ["left", "right"] if n_cameras == 2 else [f"c{k + 1}" for k in range(n_cameras)]
    cams = [RigCamera(roles[0], intr, np.eye(3), np.zeros(3), psf_sigma_px)]
    for k in range(1, n_cameras):
        angle = 2 * np.pi * (k - 1) / max(n_cameras - 1, 1)
        offset = baseline_mm * np.array([np.cos(angle), np.sin(angle), 0.0])
        # turn towards the axis: a rotation about the axis perpendicular to the offset
        axis = np.cross([0.0, 0.0, 1.0], offset / baseline_mm)
        R = Rotation.from_rotvec(-np.deg2rad(6.0) * axis).as_matrix()
        cams.append(RigCamera(roles[k], intr, R, offset, psf_sigma_px))
    return cams


def calibration(opts: SynthOptions, rng: np.random.Generator) -> Iterator[tuple[str, Capture]]:
    pitch = 25.0 if opts.target == "chessboard" else 20.0
    target = TargetSpec(
        opts.target, cols=9 if opts.target == "chessboard" else 7, rows=6, pitch_mm=pitch
    )
    cams = calibration_rig(opts.cameras, opts.scale, psf_sigma_px=opts.blur_sigma)
    for k, view in enumerate(calibration_views(target, cams, opts.views, opts.sensor(), rng)):
        yield f"view{k:02d}", view


def gauge_blocks(opts: SynthOptions, rng: np.random.Generator) -> Iterator[tuple[str, Capture]]:
    cam = gauging.camera(opts.scale, psf_sigma_px=opts.blur_sigma)
    yield "reference", gauging.reference_plane_capture(cam, opts.sensor(), rng)
    for length in (40.0, 50.0, 60.0, 70.0, 80.0):
        for k in range(opts.poses):
            block = gauging.GaugeBlock(
                length,
                rng.uniform(-15, 15),
                rng.uniform(-15, 15),
                rng.uniform(-np.pi, np.pi),
                slide_mm=(0.0, 2.90, 5.82)[k % 3],
            )
            yield (
                f"block{int(length)}_{k:02d}",
                gauging.gauge_block_capture(block, cam, opts.sensor(), rng),
            )


def cylinder(opts: SynthOptions, rng: np.random.Generator) -> Iterator[tuple[str, Capture]]:
    cam = gauging.camera(opts.scale, psf_sigma_px=opts.blur_sigma)
    yield "reference", gauging.reference_plane_capture(cam, opts.sensor(), rng)
    for k in range(opts.poses):
        centre = (rng.uniform(-20, 20), rng.uniform(-20, 20))
        yield (
            f"cylinder_{k:02d}",
            gauging.cylinder_capture(cam, opts.sensor(), rng, centre_mm=centre),
        )


def hole_plate_stations(
    opts: SynthOptions, rng: np.random.Generator
) -> Iterator[tuple[str, Capture]]:
    cams = hole_plate.rig(opts.scale, psf_sigma_px=opts.blur_sigma)
    flaws = hole_plate.PlateFlaws.random(rng)
    yield "circle_grid", hole_plate.circle_grid_capture(cams, opts.sensor(), rng)
    for k in range(3):
        yield (
            f"station{k}",
            hole_plate.station_capture(
                k, cams, opts.sensor(), rng, flaws, turn_deg=rng.uniform(-2, 2)
            ),
        )


def flange_poses(opts: SynthOptions, rng: np.random.Generator) -> Iterator[tuple[str, Capture]]:
    cams = flange.rig(scale=opts.scale, psf_sigma_px=opts.blur_sigma)
    for k in range(opts.poses):
        distance = rng.uniform(500, 3000)
        tilt = rng.uniform(-30, 30, 2)
        yield (
            f"flange_{k:02d}",
            flange.flange_capture(distance, tilt[0], tilt[1], cams, opts.sensor(), rng),
        )


def sphere_artefact(opts: SynthOptions, rng: np.random.Generator) -> Iterator[tuple[str, Capture]]:
    cams = spheres.rig(opts.scale, psf_sigma_px=opts.blur_sigma)
    art = spheres.coded_artefact(rng)
    centre = np.array([spheres.BASELINES[0] / 2, -150.0, 3000.0])
    for k, (R, t) in enumerate(spheres.trajectory(opts.poses, rng, centre)):
        yield f"pose{k:02d}", spheres.artefact_capture(art, R, t, cams, opts.sensor(), rng)


def fisheye_room(opts: SynthOptions, rng: np.random.Generator) -> Iterator[tuple[str, Capture]]:
    yield (
        "room",
        room.room_capture(
            room.rig(scale=0.32 * opts.scale, psf_sigma_px=opts.blur_sigma), opts.sensor(), rng
        ),
    )


SCENES: dict[str, Callable[[SynthOptions, np.random.Generator], Iterator[tuple[str, Capture]]]]
SCENES = {
    "calibration": calibration,
    "gauge-blocks": gauge_blocks,
    "cylinder": cylinder,
    "hole-plate": hole_plate_stations,
    "flange": flange_poses,
    "sphere-artefact": sphere_artefact,
    "fisheye-room": fisheye_room,
}


def generate(scene: str, opts: SynthOptions) -> Iterator[tuple[str, Capture]]:
    if scene not in SCENES:
        raise ValueError(f"unknown scene '{scene}' (known: {', '.join(SCENES)})")
    return SCENES[scene](opts, np.random.default_rng(opts.seed))
