"""Paper 001: backlit gauge blocks and a cylinder under a 16 mm lens on an IMX178, 0.8 m up.

World frame: the backlight's surface is Z = 0, +Z towards the camera. Parts stand on it
(optionally on a glass slide of ``slide_mm``, which raises them and is itself invisible).
"""

from dataclasses import dataclass

import numpy as np

from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, PlanePose
from measurement.planar.recipe import Measurement, PlanarGaugeParams, RectangleRegion
from measurement.synthetic.cameras import IMX178, RigCamera, look_at, make_intrinsics
from measurement.synthetic.capture import Capture, camera_truth, shoot
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Box, Cylinder, Plane, constant
from measurement.synthetic.targets import target_surface

# 2.4 um pixels behind a 16 mm lens stopped down: diffraction and residual defocus give a
# Gaussian blur of about 1.3 px; 8-bit frames with 2 DN of noise.
LENS_PSF_PX = 1.3
SENSOR = SensorModel(noise_sigma_dn=2.0)
BACKLIGHT = 0.92
PART = 0.04
GAUGE_BLOCK_SECTION = (35.0, 9.0)  # width, thickness of a rectangular gauge block, mm
# One chessboard for the intrinsic views and, lying on the backlight, for the reference plane
CALIBRATION_TARGET = TargetSpec("chessboard", cols=11, rows=8, pitch_mm=15.0, thickness_mm=2.0)


def camera(
    scale: float = 1.0, distance_mm: float = 800.0, psf_sigma_px: float = LENS_PSF_PX
) -> RigCamera:
    """The paper's camera, looking straight down at the backlight centre, slightly tilted."""
    intr = make_intrinsics(
        IMX178,
        16.0,
        dist_coeffs=(-0.03, 0.01, 0.0002, -0.0001, 0.0),
        principal_offset_px=(7.0, -5.0),
        scale=scale,
    )
    R, t = look_at(np.array([4.0, -3.0, distance_mm]), np.zeros(3), np.array([0.0, 1.0, 0.0]))
    return RigCamera("c1", intr, R, t, psf_sigma_px)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _backlight() -> Plane:
    return Plane(constant(BACKLIGHT), extent=(-150, 150, -120, 120))


@dataclass(frozen=True)
class GaugeBlock:
    """A block of ``length_mm`` lying flat (thickness up), centred at (x, y), turned by
    ``angle`` rad about Z, on a slide of ``slide_mm``."""

    length_mm: float
    x_mm: float = 0.0
    y_mm: float = 0.0
    angle: float = 0.0
    slide_mm: float = 0.0

    def corners(self) -> np.ndarray:
        """(8, 3) world corners: bottom face first (Z = slide), then top face."""
        w, h = GAUGE_BLOCK_SECTION
        hx, hy = self.length_mm / 2, w / 2
        local = np.array(
            [[sx * hx, sy * hy, 0.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        )
        R = _rot_z(self.angle)
        base = local @ R.T + [self.x_mm, self.y_mm, self.slide_mm]
        return np.vstack([base, base + np.array([0.0, 0.0, h])])

    def surface(self) -> Box:
        w, h = GAUGE_BLOCK_SECTION
        return Box(
            (self.length_mm / 2, w / 2, h / 2),
            lambda face, uv: constant(PART)(uv),
            _rot_z(self.angle),
            np.array([self.x_mm, self.y_mm, self.slide_mm + h / 2]),
        )


def block_recipe(block: GaugeBlock, reference_truth: dict) -> PlanarGaugeParams:
    """planar_gauge parameters for ``block``: regions on both end faces and one long side,
    placed from its truth, measuring the length, the squareness and an end's straightness."""
    corners = plane_frame_mm(reference_truth, block.corners())[4:]  # top face
    centre = corners.mean(axis=0)
    axis = corners[1] - corners[0]
    axis /= np.linalg.norm(axis)
    across = corners[3] - corners[0]
    across /= np.linalg.norm(across)
    end_deg = float(np.degrees(np.arctan2(across[1], across[0])))
    side_deg = float(np.degrees(np.arctan2(axis[1], axis[0])))
    half_l, half_w = block.length_mm / 2, GAUGE_BLOCK_SECTION[0] / 2
    return PlanarGaugeParams(
        regions=(
            RectangleRegion("left", tuple(centre - half_l * axis), (20.0, 3.0), end_deg),
            RectangleRegion("right", tuple(centre + half_l * axis), (20.0, 3.0), end_deg),
            RectangleRegion("side", tuple(centre + half_w * across), (20.0, 3.0), side_deg),
        ),
        measurements=(
            Measurement("length", "distance", ("left", "right")),
            Measurement("squareness", "angle", ("side", "left")),
            Measurement("flatness_left", "straightness", ("left",)),
        ),
        part_height_mm=block.slide_mm + GAUGE_BLOCK_SECTION[1],
    )


def gauge_block_scene(block: GaugeBlock) -> Scene:
    return Scene([_backlight(), block.surface()], background=(0.02,))


def gauge_block_capture(
    block: GaugeBlock, cam: RigCamera, sensor: SensorModel, rng: np.random.Generator
) -> Capture:
    frames, _ = shoot(gauge_block_scene(block), [cam], sensor, rng)
    return Capture(frames, gauge_block_truth(block, cam))


def gauge_block_truth(block: GaugeBlock, cam: RigCamera) -> dict:
    w, h = GAUGE_BLOCK_SECTION
    return {
        "scene": "gauge_block",
        "camera": camera_truth(cam),
        "length_mm": block.length_mm,
        "section_mm": [w, h],
        "pose": {"x_mm": block.x_mm, "y_mm": block.y_mm, "angle_rad": block.angle},
        "slide_mm": block.slide_mm,
        "top_height_mm": block.slide_mm + h,
        "corners_world_mm": block.corners().tolist(),
    }


def cylinder_scene(
    radius_mm: float = 18.0, height_mm: float = 14.41, centre_mm: tuple[float, float] = (0.0, 0.0)
) -> Scene:
    cyl = Cylinder(
        radius_mm, height_mm, (PART,), t_world_obj=np.array([centre_mm[0], centre_mm[1], 0.0])
    )
    return Scene([_backlight(), cyl], background=(0.02,))


def cylinder_capture(
    cam: RigCamera,
    sensor: SensorModel,
    rng: np.random.Generator,
    radius_mm: float = 18.0,
    height_mm: float = 14.41,
    centre_mm: tuple[float, float] = (0.0, 0.0),
) -> Capture:
    frames, _ = shoot(cylinder_scene(radius_mm, height_mm, centre_mm), [cam], sensor, rng)
    return Capture(
        frames,
        {
            "scene": "cylinder",
            "camera": camera_truth(cam),
            "radius_mm": radius_mm,
            "height_mm": height_mm,
            "centre_world_mm": [centre_mm[0], centre_mm[1], 0.0],
        },
    )


def reference_plane_capture(
    cam: RigCamera,
    sensor: SensorModel,
    rng: np.random.Generator,
    thickness_mm: float = CALIBRATION_TARGET.thickness_mm,
) -> Capture:
    """A chessboard of ``thickness_mm`` lying on the backlight, centred below the camera: its
    top face is the reference plane for PnP (see :func:`reference_plane_setup`)."""
    scene, truth = reference_plane_setup(cam, thickness_mm)
    frames, _ = shoot(scene, [cam], sensor, rng)
    return Capture(frames, truth)


def reference_plane_setup(
    cam: RigCamera,
    thickness_mm: float = CALIBRATION_TARGET.thickness_mm,
    centre_mm: tuple[float, float] = (0.0, 0.0),
    angle: float = 0.0,
) -> tuple[Scene, dict]:
    """The scene and truth of a reference-plane view: the board centred at ``centre_mm`` on
    the backlight, turned by ``angle`` rad about Z.

    The board's Z axis points down, away from the camera, as OpenCV's detections have it
    (X along world X, Y along world -Y when unturned), so ``R_world_board``,
    ``t_world_board`` dropped by the thickness are the true measuring-plane frame:
    ``plane_frame_mm`` maps world to it.
    """
    pts = CALIBRATION_TARGET.object_points()
    R_wb = _rot_z(angle) @ np.diag([1.0, -1.0, -1.0])
    t_wb = np.array([*centre_mm, thickness_mm]) - R_wb @ pts.mean(axis=0)
    board = target_surface(CALIBRATION_TARGET, R_wb, t_wb)
    truth = {
        "scene": "reference_plane",
        "camera": camera_truth(cam),
        "target": {
            "kind": "chessboard",
            "cols": CALIBRATION_TARGET.cols,
            "rows": CALIBRATION_TARGET.rows,
            "pitch_mm": CALIBRATION_TARGET.pitch_mm,
        },
        "thickness_mm": thickness_mm,
        "R_world_board": R_wb.tolist(),
        "t_world_board": t_wb.tolist(),
        "object_points": pts.tolist(),
    }
    return Scene([board, _backlight()], background=(0.02,)), truth


def true_calibration(cam: RigCamera, reference_truth: dict) -> Calibration:
    """The exact camera and measuring plane (the backlight's surface) of the cell, for tests
    that separate the pipeline's error from the calibration's."""
    R_wb = np.array(reference_truth["R_world_board"])
    t_wb = np.array(reference_truth["t_world_board"]) - [0.0, 0.0, reference_truth["thickness_mm"]]
    R_cp = cam.R_world_cam.T @ R_wb
    t_cp = cam.R_world_cam.T @ (t_wb - cam.t_world_cam)
    return Calibration({cam.role: cam.intrinsics}, {cam.role: PlanePose(R_cp, t_cp)})


def plane_frame_mm(reference_truth: dict, points_world: np.ndarray) -> np.ndarray:
    """World points (N, 3) mm -> (N, 2) mm in the measuring-plane frame that a reference
    plane calibration from a view with ``reference_truth`` (:func:`reference_plane_setup`)
    finds."""
    R = np.array(reference_truth["R_world_board"])
    t = np.array(reference_truth["t_world_board"])
    return ((np.asarray(points_world) - t) @ R)[:, :2]
