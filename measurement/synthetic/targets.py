"""Calibration targets (chessboards, circle grids) at random poses, for 1, 2 or 3+ cameras."""

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.calibration.target import TargetSpec
from measurement.camera import project_points
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.capture import Capture, camera_truth, shoot
from measurement.synthetic.patterns import Dots, bitmap, chessboard
from measurement.synthetic.render import Scene
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Plane

CHARUCO_PX_PER_MM = 12.0  # print resolution of rendered ChArUco boards


def target_surface(
    target: TargetSpec,
    R_world_board: np.ndarray,
    t_world_board: np.ndarray,
    flatness_mm: float = 0.0,
) -> Plane:
    """The printed target as a plane; flatness_mm: peak bow (a paraboloid, 0 at the centre)."""
    if target.kind == "chessboard":
        pattern = chessboard(target.cols, target.rows, target.pitch_mm)
    elif target.kind == "charuco":
        ppm = CHARUCO_PX_PER_MM
        size = (
            round((target.cols + 1) * target.pitch_mm * ppm),
            round((target.rows + 1) * target.pitch_mm * ppm),
        )
        pattern = bitmap(target.charuco_board().generateImage(size, marginSize=0), ppm)
    else:
        radius = target.dot_radius_mm or target.pitch_mm * 0.3
        pts = target.object_points()[:, :2]
        pattern = Dots(pts, np.full(len(pts), radius), dot=0.1, background=0.9)
    height = None
    x0, x1, y0, y1 = target.bounds()
    if flatness_mm:
        cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) / 2

        def height(xy: np.ndarray) -> np.ndarray:
            r2 = ((xy[:, 0] - cx) ** 2 + (xy[:, 1] - cy) ** 2) / half**2
            return flatness_mm * r2

    return Plane(pattern, R_world_board, t_world_board, extent=target.bounds(), height=height)


def _project(
    cam: RigCamera, R_world_board: np.ndarray, t_world_board: np.ndarray, pts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Target points -> pixels (N, 2) and camera-frame depth (N,)."""
    p_cam = cam.world_to_cam(pts @ R_world_board.T + t_world_board)
    return project_points(p_cam, cam.intrinsics), p_cam[:, 2]


def random_board_pose(
    target: TargetSpec,
    cameras: list[RigCamera],
    rng: np.random.Generator,
    fill: tuple[float, float] = (0.35, 0.6),
    tilt_max_deg: float = 40.0,
    margin_px: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A pose (R_world_board, t_world_board) where the whole target is seen by every camera.

    The board centre goes on the ray of a uniformly drawn pixel of the first camera (image
    coverage), at the distance where it fills ``fill`` of the image width, tilted by up to
    ``tilt_max_deg`` about a random in-plane axis.
    """
    ref = cameras[0]
    K = ref.intrinsics.camera_matrix
    pts = target.object_points()
    x0, x1, y0, y1 = target.bounds()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0.0]])
    width = x1 - x0
    for _ in range(500):
        f = rng.uniform(*fill)
        dist = K[0, 0] * width / (f * ref.intrinsics.width)
        u = rng.uniform(0.15, 0.85) * ref.intrinsics.width
        v = rng.uniform(0.15, 0.85) * ref.intrinsics.height
        ray = np.linalg.solve(K, [u, v, 1.0])
        ray /= np.linalg.norm(ray)
        axis_angle = rng.uniform(0, 2 * np.pi)
        tilt = np.deg2rad(rng.uniform(0, tilt_max_deg))
        spin = np.deg2rad(rng.uniform(-20, 20))
        R_cam_board = (
            Rotation.from_rotvec(tilt * np.array([np.cos(axis_angle), np.sin(axis_angle), 0]))
            * Rotation.from_rotvec([0, 0, spin])
        ).as_matrix()
        t_cam_board = dist * ray - R_cam_board @ centre
        R_world_board = ref.R_world_cam @ R_cam_board
        t_world_board = ref.R_world_cam @ t_cam_board + ref.t_world_cam
        ok = True
        for cam in cameras:
            for check in (pts, corners):
                px, z = _project(cam, R_world_board, t_world_board, check)
                w, h = cam.intrinsics.width, cam.intrinsics.height
                if (
                    (z <= 0).any()
                    or (px < margin_px).any()
                    or (px[:, 0] > w - margin_px).any()
                    or (px[:, 1] > h - margin_px).any()
                ):
                    ok = False
        if ok:
            return R_world_board, t_world_board
    raise RuntimeError("no board pose found that all cameras see: check the rig and target")


def board_scene(
    target: TargetSpec,
    R_world_board: np.ndarray,
    t_world_board: np.ndarray,
    flatness_mm: float = 0.0,
) -> Scene:
    """The target alone before a grey background, as calibration views show it."""
    return Scene(
        [target_surface(target, R_world_board, t_world_board, flatness_mm)], background=(0.3,)
    )


def calibration_views(
    target: TargetSpec,
    cameras: list[RigCamera],
    n_views: int,
    sensor: SensorModel,
    rng: np.random.Generator,
    tilt_max_deg: float = 40.0,
    fill: tuple[float, float] = (0.35, 0.6),
    flatness_mm: float = 0.0,
) -> list[Capture]:
    """``n_views`` captures of the target, each seen whole by every camera.

    Truth per view: the board pose and, per camera, the exact image points of the target
    points (the projected dot centres for grids, not ellipse centres).
    """
    pts = target.object_points()
    views = []
    for _ in range(n_views):
        R_wb, t_wb = random_board_pose(target, cameras, rng, fill, tilt_max_deg)
        frames, _ = shoot(board_scene(target, R_wb, t_wb, flatness_mm), cameras, sensor, rng)
        truth = {
            "target": {
                "kind": target.kind,
                "cols": target.cols,
                "rows": target.rows,
                "pitch_mm": target.pitch_mm,
                "flatness_mm": flatness_mm,
            },
            "object_points": pts.tolist(),
            "R_world_board": R_wb.tolist(),
            "t_world_board": t_wb.tolist(),
            "cameras": {c.role: camera_truth(c) for c in cameras},
            "image_points": {c.role: _project(c, R_wb, t_wb, pts)[0].tolist() for c in cameras},
        }
        views.append(Capture(frames, truth))
    return views
