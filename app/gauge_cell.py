"""The demo's gauge-block cell (paper 001's backlit camera, rendered at quarter scale): images
and request bodies for the demo and the end-to-end tests.

Quarter scale (768 x 512 px) renders a frame in about half a second (4 x supersampling for
the measured blocks, 2 x for the boards, whose corners are found well enough with it), which
keeps the demo's start to a few seconds; a block is rendered once and each job's frame is a
fresh exposure of it (new sensor noise), as repeated shots of one part would be.
"""

from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
from pydantic import TypeAdapter

from measurement.camera import Calibration
from measurement.planar.recipe import PlanarGaugeParams
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import gauging
from measurement.synthetic.render import Scene, render_radiance
from measurement.synthetic.targets import board_scene, random_board_pose

SCALE = 0.25
SUPERSAMPLE = 4
BOARD_SUPERSAMPLE = 2
BLOCK = gauging.GaugeBlock(60.0, 2.0, -4.0, 0.3, 2.9)
LONG_BLOCK = replace(BLOCK, length_mm=60.1)  # out of the recipe's +-0.05 mm
TARGET = gauging.CALIBRATION_TARGET
# Tolerances this cell's gauge is capable of (2U/T: length about 0.2, squareness 0.25); the
# end's flatness (u about 0.05 mm) takes 0.4 of its 0.5 mm, which the job page flags.
FEATURES = (
    {"name": "length", "nominal": 60.0, "lower_tol": -0.05, "upper_tol": 0.05},
    {"name": "squareness", "nominal": 90.0, "lower_tol": -0.3, "upper_tol": 0.3},
    {"name": "flatness_left", "nominal": 0.0, "upper_tol": 0.5},  # one-sided: at most 0.5
)


@dataclass(frozen=True)
class GaugeCell:
    camera: gauging.RigCamera
    reference_truth: dict[str, Any]

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.intrinsics.width, self.camera.intrinsics.height

    def calibration(self) -> Calibration:
        """The renderer's exact camera and measuring plane."""
        return gauging.true_calibration(self.camera, self.reference_truth)

    def recipe_params(self) -> dict[str, Any]:
        """planar_gauge parameters (JSON) for BLOCK: its regions come from BLOCK's truth."""
        params = gauging.block_recipe(BLOCK, self.reference_truth)
        return TypeAdapter(PlanarGaugeParams).dump_python(params, mode="json")

    def rig_body(self, name: str) -> dict[str, Any]:
        w, h = self.size
        return {
            "name": name,
            "description": "Backlit gauge blocks under a 16 mm lens, 0.8 m up (quarter scale)",
            "cameras": [{"role": "c1", "width": w, "height": h, "model": "IMX178, binned 4x4"}],
        }

    def calibration_session_body(self, rig_id: int, name: str) -> dict[str, Any]:
        t = TARGET
        return {
            "rig_id": rig_id,
            "name": name,
            "mode": "reference_plane",
            "camera_model": "pinhole",
            "target": {
                "kind": t.kind,
                "cols": t.cols,
                "rows": t.rows,
                "pitch_mm": t.pitch_mm,
                "thickness_mm": t.thickness_mm,
            },
        }


def gauge_cell() -> GaugeCell:
    cam = gauging.camera(SCALE)
    _, truth = gauging.reference_plane_setup(cam)
    return GaugeCell(cam, truth)


def _render(cell: GaugeCell, scene: Scene, supersample: int = SUPERSAMPLE) -> Any:
    return render_radiance(scene, cell.camera, supersample=supersample)


def block_frames(cell: GaugeCell, block: gauging.GaugeBlock, seeds: list[int]) -> list[np.ndarray]:
    """One exposure of ``block`` per seed (8-bit grey frames)."""
    radiance = _render(cell, gauging.gauge_block_scene(block))
    return [exposure(radiance, gauging.SENSOR, np.random.default_rng(s)) for s in seeds]


def calibration_images(cell: GaugeCell, n_views: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """(file name, frame): ``n_views`` board views named view01.png... and the board lying on
    the backlight as ref01.png (the reference-plane view)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_views):
        R, t = random_board_pose(TARGET, [cell.camera], rng, tilt_max_deg=35.0)
        board = board_scene(TARGET, R, t)
        out.append((f"view{k + 1:02d}.png", _render(cell, board, BOARD_SUPERSAMPLE)))
    ref_scene, _ = gauging.reference_plane_setup(cell.camera)
    out.append(("ref01.png", _render(cell, ref_scene, BOARD_SUPERSAMPLE)))
    return [(name, exposure(rad, gauging.SENSOR, rng)) for name, rad in out]


def blank_frame(cell: GaugeCell, seed: int) -> np.ndarray:
    """The backlight with no part on it: the recipe's edges are missing."""
    w, h = cell.size
    rng = np.random.default_rng(seed)
    level = 255 * gauging.BACKLIGHT
    return np.clip(rng.normal(level, 2.0, (h, w)), 0, 255).astype(np.uint8)


def png(pixels: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", pixels)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()
