"""Render times of the synthetic cell, per scene and resolution (2-core machine)."""

import statistics
import time
from collections.abc import Callable

import numpy as np

from measurement.calibration.target import TargetSpec
from measurement.synthetic.cameras import IMX226, RigCamera, look_at, make_intrinsics
from measurement.synthetic.capture import Capture, shoot
from measurement.synthetic.catalog import calibration_rig
from measurement.synthetic.cells import gauging, hole_plate, room, spheres
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import calibration_views, target_surface

SENSOR = SensorModel(noise_sigma_dn=2.0)


def chessboard_12mp(rng: np.random.Generator) -> object:
    intr = make_intrinsics(IMX226, 6.0, dist_coeffs=(-0.1, 0.05, 0.0005, -0.0003, 0.01))
    R, t = look_at(
        np.array([30.0, 20.0, 215.0]), np.array([60.0, 45.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    target = TargetSpec("chessboard", cols=11, rows=8, pitch_mm=15.0)
    cam = RigCamera("c1", intr, R, t, 0.8)
    return shoot(
        Scene([target_surface(target, np.eye(3), np.zeros(3))], background=(0.3,)),
        [cam],
        SENSOR,
        rng,
    )


def cases() -> list[tuple[str, str, Callable[[np.random.Generator], object]]]:
    plate_cams = hole_plate.rig()
    gauge_cam = gauging.camera()
    art_cams = spheres.rig(scale=0.5)
    centre = np.array([spheres.BASELINES[0] / 2, -150.0, 3000.0])

    def artefact(rng: np.random.Generator) -> Capture:
        art = spheres.coded_artefact(rng)
        R, t = spheres.trajectory(3, rng, centre)[1]
        return spheres.artefact_capture(art, R, t, art_cams, SENSOR, rng)

    return [
        ("chessboard, 6 mm on IMX226", "1 x 4000x3000", chessboard_12mp),
        (
            "hole plate station (paper 000)",
            "2 x 4000x3000",
            lambda rng: hole_plate.station_capture(
                1, plate_cams, SENSOR, rng, hole_plate.PlateFlaws.random(rng)
            ),
        ),
        (
            "gauge block (paper 001)",
            "1 x 3072x2048",
            lambda rng: gauging.gauge_block_capture(
                gauging.GaugeBlock(60.0, 5, 3, 0.3, 2.9), gauge_cam, SENSOR, rng
            ),
        ),
        (
            "calibration view, stereo",
            "2 x 1280x960",
            lambda rng: calibration_views(TargetSpec(), calibration_rig(2), 1, SENSOR, rng),
        ),
        ("sphere artefact (paper 003)", "3 x 2736x1824", artefact),
        (
            "fisheye room (paper 004)",
            "2 x 1280x960",
            lambda rng: room.room_capture(room.rig(), SENSOR, rng),
        ),
    ]


def main(quick: bool) -> None:
    runs = 1 if quick else 3
    print(f"Render times, seconds (median of {runs} after a warm-up; radiance + sensor model)")
    print(f"{'scene':34} {'frames':16} {'median s':>9} {'min s':>7}  per 12 MP frame")
    for name, frames, fn in cases():
        fn(np.random.default_rng(0))  # warm-up
        times = []
        for k in range(runs):
            t0 = time.perf_counter()
            fn(np.random.default_rng(k + 1))
            times.append(time.perf_counter() - t0)
        n, w, h = frames.split(" x ")[0], *frames.split(" x ")[1].split("x")
        per_12mp = statistics.median(times) / (int(n) * int(w) * int(h) / 12e6)
        print(
            f"{name:34} {frames:16} {statistics.median(times):9.2f} {min(times):7.2f}"
            f"  {per_12mp:6.2f}"
        )
