"""Paper 002's flange cell on two renderers: stereo pairs of a tilted pipe flange 0.5-3 m
away, with exact truth, for the flange_pose pipeline.

- own renderer (measurement.synthetic.render): the rig's lenses with their distortion, the
  bore a dark disc on the face;
- Mitsuba 3 (measurement.synthetic.pathtraced), a path tracer nobody here wrote: the same
  scene with painted surfaces that have a sheen, a sky and a distant light, the bore an
  open pipe, the flange's rim; distortion-free lenses, its own pixel filter. Its renders
  are kept in data/bench-cache/.
Each rig is calibrated from chessboard views rendered by the same renderer, through a stereo
calibration session (never the truth).
"""

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from bench.cache import cached_radiance
from measurement.calibration.session import Shot, run_session
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration
from measurement.synthetic import pathtraced
from measurement.synthetic.cameras import RigCamera, true_calibration
from measurement.synthetic.capture import exposure
from measurement.synthetic.cells import flange
from measurement.synthetic.cells.flange import FlangeScene, FlangeSpec
from measurement.synthetic.render import Radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import calibration_views, random_board_pose

SENSOR = SensorModel(noise_sigma_dn=2.0)
# 12 x 9 squares of 50 mm (600 x 450 mm): views fill 35-60 % of the width at 1.25-2.1 m,
# the middle of the working range, with squares of 38-64 px
BOARD = TargetSpec("chessboard", cols=11, rows=8, pitch_mm=50.0)
BOARD_DEPTH = 2  # path depth of the board renders: a flat print has no interreflections
CALIBRATION_SEED = 21

Renderer = Callable[[FlangeScene, int], dict[str, Radiance]]
"""A laid-out scene and the pair's seed -> the radiance each camera records, by role."""


@dataclass
class FlangeCell:
    """A rendered flange cell: its rig, the calibration computed from its rendered boards,
    the exact one, and its renderer."""

    name: str
    cams: tuple[RigCamera, RigCamera]
    calibration: Calibration
    truth: Calibration
    render: Renderer

    def pair(self, spec: FlangeSpec, seed: int) -> tuple[dict[str, np.ndarray], dict]:
        """The stereo pair of ``spec`` ({"left", "right"}: BGR uint8) and its truth
        (flange.truth); ``seed`` draws the textures, the distractor's place and the noise."""
        rng = np.random.default_rng(seed)
        scene = flange.flange_scene(spec, self.cams, rng)
        frames = flange.frames(scene, self.cams, self.render(scene, seed), SENSOR, rng)
        return frames, flange.truth(scene, self.cams)


def _calibrate(
    cams: tuple[RigCamera, RigCamera], frames: list[dict[str, np.ndarray]]
) -> Calibration:
    """A stereo calibration session over views of BOARD (frames by role per view), as
    hole_plate.calibrate_from_views runs one over its own board: the rig's Calibration with
    the right camera's pose. The model (k1, k2, tangential) holds both rigs' lenses."""
    shots = {
        c.role: [Shot(f"v{k:02d}", f"{c.role}{k:02d}", v[c.role]) for k, v in enumerate(frames)]
        for c in cams
    }
    sizes = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in cams}
    result = run_session(shots, BOARD, "pinhole", "stereo", sizes, lambda f, s: None)
    intrinsics, poses = result.rig()
    return Calibration(intrinsics, {}, poses)


def own_cell(views: int, scale: float = 1.0, baseline_mm: float = 120.0) -> FlangeCell:
    """The ray caster's cell, calibrated from ``views`` rendered board views."""
    cams = flange.rig(baseline_mm, scale)
    captures = calibration_views(
        BOARD, list(cams), views, SENSOR, np.random.default_rng(CALIBRATION_SEED)
    )
    return FlangeCell(
        "own renderer",
        cams,
        _calibrate(cams, [c.frames for c in captures]),
        true_calibration(cams),
        partial(_own_render, cams),
    )


def _own_render(
    cams: tuple[RigCamera, RigCamera], scene: FlangeScene, seed: int
) -> dict[str, Radiance]:
    """The ray caster's radiance per camera (cached too: a 1280 x 960 pair takes 40 s)."""
    key = {"name": "own-flange", **_scene_key(scene)}
    return {
        c.role: cached_radiance({**key, "cam": c}, partial(flange.radiance, scene, c)) for c in cams
    }


def _board(mi: Any, cam: RigCamera, R: np.ndarray, t: np.ndarray, spp: int, seed: int) -> Radiance:
    """Mitsuba's radiance of BOARD at (R, t) as ``cam`` records it (cached)."""

    def make() -> Radiance:
        shapes = pathtraced.board_shapes(mi, [pathtraced.Board(BOARD, R, t)], cam)
        return pathtraced.render(mi, shapes, cam, spp, BOARD_DEPTH, seed)

    key = {
        "name": "mitsuba-flange-board",
        "board": BOARD,
        "spp": spp,
        "max_depth": BOARD_DEPTH,
        "seed": seed,
        "R": R,
        "t": t,
        "cam": cam,
    }
    return cached_radiance(key, make)


def _board_views(
    mi: Any, cams: tuple[RigCamera, RigCamera], views: int, spp: int
) -> list[dict[str, np.ndarray]]:
    """Mitsuba's frames of ``views`` board poses, drawn as calibration_views draws them."""
    rng = np.random.default_rng(CALIBRATION_SEED)
    frames = []
    for k in range(views):
        R, t = random_board_pose(BOARD, list(cams), rng)
        frames.append({c.role: exposure(_board(mi, c, R, t, spp, k), SENSOR, rng) for c in cams})
    return frames


def _scene_key(scene: FlangeScene) -> dict:
    """What a Mitsuba render of the scene depends on beyond the camera and samples: the
    layout (its textures sampled, as code may change them), the materials and the light."""
    probe = np.random.default_rng(0).uniform(-500.0, 500.0, (64, 2))
    return {
        "layout": scene,
        "textures": (scene.face_texture(probe), scene.wall_texture(probe)),
        "materials": (
            flange.RING_RGB,
            flange.BAR_RGB,
            pathtraced.FLANGE_LIGHTING,
            pathtraced.SHEEN,
            pathtraced.PAINT_ALPHA,
            pathtraced.RIM,
            pathtraced.BORE_ALBEDO,
            pathtraced.TEXELS,
        ),
    }


def mitsuba_cell(
    views: int, spp: int, scale: float = 1.0, baseline_mm: float = 120.0
) -> FlangeCell:
    """Mitsuba's cell (distortion-free lenses), calibrated from ``views`` board views, its
    pairs path traced with ``spp`` samples per pixel (rounded up by Mitsuba's sampler to a
    product of two near-equal numbers: 36 rather than 32)."""
    mi = pathtraced.load(rgb=True)
    left, right = (pathtraced.undistorted(c) for c in flange.rig(baseline_mm, scale))
    cams = (left, right)

    def render(scene: FlangeScene, seed: int) -> dict[str, Radiance]:
        def make(cam: RigCamera) -> Radiance:
            mi = pathtraced.load(rgb=True)  # another cell may have set another variant since
            shapes = pathtraced.flange_shapes(mi, scene, cams)
            return pathtraced.render(mi, shapes, cam, spp, seed=seed, rgb=True)

        key = {"name": "mitsuba-flange", "spp": spp, "seed": seed, **_scene_key(scene)}
        return {c.role: cached_radiance({**key, "cam": c}, partial(make, c)) for c in cams}

    return FlangeCell(
        "Mitsuba 3",
        cams,
        _calibrate(cams, _board_views(mi, cams, views, spp)),
        true_calibration(cams),
        render,
    )
