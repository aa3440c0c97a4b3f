"""Paper 003's cell on two renderers: three 20 MP cameras (Basler acA5472, 12 mm lenses, the
paper's baselines) watch the coded artefact of 11 white spheres 2-3 m away, carried by a
robot; for the spheres benchmark (bench/spheres.py).

- own renderer (measurement.synthetic.render): the ray caster's spheres (albedo shaded by a
  light from the cameras' side) through the rig's lenses with their distortion, rendered
  window by window about each sphere (cells.spheres.artefact_radiance, 3-4 s a triplet);
- Mitsuba 3 (measurement.synthetic.pathtraced), a path tracer nobody here wrote: matt white
  spheres under a sky and a distant light, darker towards their outlines, before a dark
  backdrop. Each sphere is path traced in a window of a distortion-free camera whose film
  holds all of the lens's image (pathtraced.covering) and resampled onto the real lens's
  pixels (pathtraced.through_lens), so both renderers show the same lenses, distortion
  included; all windows of a triplet in 3-4 Mitsuba renders (pathtraced.render_batch),
  about 30 s a triplet on 2 cores, kept in data/bench-cache/ (bench.cache).

Away from the spheres both renderers' frames are a uniform background (the spheres are all
there is), full resolution 5472 x 3648, grey uint8 (SENSOR). Each rig is calibrated from
views of the paper's A0 chessboard (19 x 12 inner corners of 54.5 mm) rendered by the same
renderer, windows about the board likewise kept on disk, through a "multi" calibration
session (each camera, the pairs, the loop closure, the bundle adjustment of all three):
``SphereCell.calibrate``.
World frame: camera c1's. Poses are (R_world_art, t_world_art): x_world = R @ x_art + t.
"""

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from bench.cache import cached_radiance
from measurement.calibration.session import SessionResult, Shot, run_session
from measurement.calibration.target import TargetSpec
from measurement.camera import Calibration, project_points, undistort_points
from measurement.pose import rotation_angle_deg
from measurement.synthetic import pathtraced
from measurement.synthetic.cameras import RigCamera, true_calibration
from measurement.synthetic.capture import camera_truth, exposure
from measurement.synthetic.cells import spheres
from measurement.synthetic.cells.spheres import Artefact
from measurement.synthetic.render import Radiance, RayGrid, render_radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.targets import board_scene, random_board_pose

Pose = tuple[np.ndarray, np.ndarray]
Window = tuple[int, int, int, int]

SENSOR = SensorModel(noise_sigma_dn=2.0)
ARTEFACT_SEED = 4  # the cell's artefact: coded_artefact of this seed (1.78 x 0.32 m)
WINDOW_MARGIN_PX = 32  # rendered about each sphere's outline
DISTANCE_MM = (2000.0, 3000.0)  # of the artefact's origin from the cameras' mean centre
TILT_MAX_DEG = 30.0  # of the artefact's normal off the cameras' mean axis
SPIN_MAX_DEG = 45.0  # of its long axis off the images' rows (either way round)
IMAGE_MARGIN_PX = 40  # every outline this far inside every image
GAP_PX = 25.0  # between any two outlines in any image
SPP = 36  # Mitsuba's samples per pixel for the spheres (6 x 6): 1 DN of noise (the sensor's: 2)
SPHERE_DEPTH = 3  # path depth: direct light and one bounce
# the paper's A0 board: 19 x 12 inner corners of 54.5 mm (20 x 13 squares, even x odd, so
# not centrosymmetric), seen whole by all three cameras 1.6-3.0 m away
BOARD = TargetSpec("chessboard", cols=19, rows=12, pitch_mm=54.5)
BOARD_FILL = (0.37, 0.7)  # of the image's width: 1.6-3.0 m
BOARD_TILT_DEG = 40.0
BOARD_BACKGROUND = 0.3  # what both renderers show around a board (targets.board_scene)
# the ray caster's area samples per pixel side on the boards: half the time of its default
# 8, the frames within 1 DN of it (0.00014 RMS)
BOARD_SUPERSAMPLE = 4
BOARD_SPP = 4  # the boards' path tracing (2 x 2): 5 DN of noise on the light squares (sensor: 2)
BOARD_DEPTH = 2  # a flat print has no interreflections
BOARD_TILE_PX = 1024  # Mitsuba's board tiles: 4 M samples a render at BOARD_SPP
CALIBRATION_VIEWS = 15
CALIBRATION_SEED = 31


def default_artefact() -> Artefact:
    return spheres.coded_artefact(np.random.default_rng(ARTEFACT_SEED))


# ---------------------------------------------------------------------------------------
# poses


def _axes(cameras: Sequence[RigCamera]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cameras' mean centre and the frame of their mean view: right, down, forward."""
    eye = np.mean([c.t_world_cam for c in cameras], axis=0)
    a = np.mean([c.R_world_cam[:, 2] for c in cameras], axis=0)
    a /= np.linalg.norm(a)
    down = np.mean([c.R_world_cam[:, 1] for c in cameras], axis=0)
    down -= (down @ a) * a
    down /= np.linalg.norm(down)
    return eye, np.cross(down, a), down, a


def _facing(art: Artefact, cameras: Sequence[RigCamera]) -> np.ndarray:
    """R_world_art that lays the artefact's long axis along the images' rows, its +Z (its
    plane's normal) towards the cameras."""
    _, right, down, a = _axes(cameras)
    _, _, vt = np.linalg.svd(art.centres[:, :2] - art.centres[:, :2].mean(axis=0))
    V = np.eye(3)
    V[:2, :2] = vt.T  # columns: the long axis, the short one (artefact frame)
    if np.linalg.det(V) < 0:
        V[:, 1] *= -1
    return np.column_stack([right, -down, -a]) @ V.T


def _oriented(
    base: np.ndarray, normal: np.ndarray, spin: float, tilt: float, tilt_axis: float | np.ndarray
) -> np.ndarray:
    """base turned by ``spin`` rad about ``normal``, then tilted by ``tilt`` rad about an
    axis square to it: at angle ``tilt_axis`` rad from normal x (0, 1, 0), or the world
    vector given (made square to the normal after the spin)."""
    spun = Rotation.from_rotvec(spin * normal)
    if isinstance(tilt_axis, np.ndarray):
        axis = spun.apply(tilt_axis)
        axis = axis - (axis @ normal) * normal
    else:
        e1 = np.cross(normal, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        axis = np.cos(tilt_axis) * e1 + np.sin(tilt_axis) * np.cross(normal, e1)
    axis /= np.linalg.norm(axis)
    return (Rotation.from_rotvec(tilt * axis) * spun).as_matrix() @ base


def world_centres(art: Artefact, pose: Pose) -> np.ndarray:
    R, t = pose
    return art.centres @ np.asarray(R).T + np.asarray(t)


def visibility(
    art: Artefact,
    pose: Pose,
    cameras: Sequence[RigCamera],
    margin_px: float = 0.0,
    gap_px: float = 0.0,
) -> dict[str, np.ndarray]:
    """By role, which spheres the camera sees whole (cells.spheres.seen)."""
    world = world_centres(art, pose)
    return {c.role: spheres.seen(world, art.diameters, c, margin_px, gap_px) for c in cameras}


def clear_view(art: Artefact, pose: Pose, cameras: Sequence[RigCamera]) -> bool:
    """Every sphere inside every image IMAGE_MARGIN_PX from its border, no two outlines
    closer than GAP_PX in any image."""
    seen = visibility(art, pose, cameras, IMAGE_MARGIN_PX, GAP_PX)
    return all(v.all() for v in seen.values())


def _draw_pose(
    rng: np.random.Generator,
    art: Artefact,
    cameras: Sequence[RigCamera],
    distance: tuple[float, float],
    tilt_deg: tuple[float, float],
    spin_deg: float,
    offset: tuple[float, float],
    endwise: bool = False,
) -> Pose:
    """A pose as bench_poses draws them; endwise: tilted about the artefact's short axis
    (its long axis turned towards the cameras), else about a random axis."""
    eye, right, down, a = _axes(cameras)
    d = rng.uniform(*distance)
    ray = a + rng.uniform(-1, 1) * offset[0] * right + rng.uniform(-1, 1) * offset[1] * down
    t = eye + d * ray / np.linalg.norm(ray)
    spin = np.deg2rad(rng.uniform(-spin_deg, spin_deg) + 180.0 * rng.integers(2))
    tilt = np.deg2rad(rng.uniform(*tilt_deg))
    axis = -down if endwise else rng.uniform(0, 2 * np.pi)
    return _oriented(_facing(art, cameras), -a, spin, tilt, axis), t


def bench_poses(
    n: int,
    rng: np.random.Generator,
    art: Artefact | None = None,
    cameras: Sequence[RigCamera] | None = None,
    distance_mm: tuple[float, float] = DISTANCE_MM,
    tilt_max_deg: float = TILT_MAX_DEG,
    spin_max_deg: float = SPIN_MAX_DEG,
) -> list[Pose]:
    """``n`` artefact poses (R_world_art, t_world_art): its origin ``distance_mm`` from the
    cameras' mean centre, near their mean axis (rays within about 0.2 x 0.12 rad of it), its
    plane's normal tilted 0..tilt_max_deg off that axis about a random axis, its long axis
    within spin_max_deg of the images' rows; redrawn until clear_view (all 11 spheres whole
    in all three images, none near another). Draws needing a long reach are redrawn more
    often: near distances are rarer than far ones."""
    art = art or default_artefact()
    cameras = list(cameras or spheres.rig())
    poses: list[Pose] = []
    for _ in range(2000 * n):
        if len(poses) == n:
            return poses
        pose = _draw_pose(
            rng, art, cameras, distance_mm, (0.0, tilt_max_deg), spin_max_deg, (0.2, 0.12)
        )
        if clear_view(art, pose, cameras):
            poses.append(pose)
    raise RuntimeError(f"found only {len(poses)} of {n} clear artefact poses")


def degraded_poses(
    n: int,
    rng: np.random.Generator,
    seen: tuple[int, int] = (3, 5),
    how: Literal["outside", "occluded"] = "outside",
    min_views: int = 2,
    art: Artefact | None = None,
    cameras: Sequence[RigCamera] | None = None,
) -> list[Pose]:
    """``n`` poses where only seen[0]..seen[1] spheres are seen whole (inside the image,
    not hidden, cells.spheres.seen) by at least ``min_views`` cameras: "outside", the
    artefact pushed off to the side of the views (its normal 0-30 degrees off their axis);
    "occluded", turned nearly end-on (its long axis 82-89 degrees off the images' plane),
    so that spheres hide each other in one view or another (seldom in all: count them with
    min_views=3).
    The truth of a capture says which spheres each camera sees."""
    art = art or default_artefact()
    cameras = list(cameras or spheres.rig())
    if how == "outside":
        tilt, offset, spin = (0.0, TILT_MAX_DEG), (0.55, 0.4), 180.0
    else:
        tilt, offset, spin = (82.0, 89.0), (0.12, 0.08), 15.0
    poses: list[Pose] = []
    for _ in range(5000 * n):
        if len(poses) == n:
            return poses
        pose = _draw_pose(
            rng, art, cameras, DISTANCE_MM, tilt, spin, offset, endwise=how == "occluded"
        )
        views = np.sum(list(visibility(art, pose, cameras).values()), axis=0)
        if seen[0] <= np.sum(views >= min_views) <= seen[1]:
            poses.append(pose)
    raise RuntimeError(f"found only {len(poses)} of {n} degraded artefact poses")


# ---------------------------------------------------------------------------------------
# the cells


@dataclass
class SphereCell:
    """A rendered cell: its rig (true intrinsics and poses), the artefact, the sensor, and
    its renderer of the spheres (world centres, seed -> radiance by role) and of the board
    (R_world_board, t_world_board, view -> radiance by role). render_s: the seconds each
    capture's radiance took (cache reads included)."""

    name: str
    cameras: list[RigCamera]
    artefact: Artefact
    sensor: SensorModel
    spheres_radiance: Callable[[np.ndarray, int], dict[str, Radiance]]
    board_radiance: Callable[[np.ndarray, np.ndarray, int], dict[str, Radiance]]
    render_s: list[float] = field(default_factory=list)

    def capture(
        self, R: np.ndarray, t: np.ndarray, seed: int
    ) -> tuple[dict[str, np.ndarray], dict]:
        """The three frames of the artefact at (R_world_art, t_world_art) ({"c1", "c2", "c3"}:
        (3648, 5472) uint8 grey at full scale) and the truth: centres_world_mm (11, 3),
        centres_artefact_mm, diameters_mm (11,), R_world_artefact, t_world_artefact; by
        role, centres_px (11, 2) (the centres' images, not the outlines' centres),
        outline_radius_px (11,) (the radius of a circle of the outline's area; NaN where it
        does not project), seen (11,) bool (whole in the image and not hidden), and the
        cameras (capture.camera_truth). ``seed`` draws the noise (and Mitsuba's samples)."""
        art = self.artefact
        R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
        world = world_centres(art, (R, t))
        t0 = time.perf_counter()
        radiance = self.spheres_radiance(world, seed)
        self.render_s.append(time.perf_counter() - t0)
        rng = np.random.default_rng(seed)
        frames = {c.role: exposure(radiance[c.role], self.sensor, rng) for c in self.cameras}
        truth = {
            "scene": "sphere_artefact",
            "renderer": self.name,
            "seed": seed,
            "centres_world_mm": world,
            "centres_artefact_mm": art.centres.copy(),
            "diameters_mm": art.diameters.copy(),
            "R_world_artefact": R,
            "t_world_artefact": t,
            "centres_px": {
                c.role: project_points(c.world_to_cam(world), c.intrinsics) for c in self.cameras
            },
            "outline_radius_px": {
                c.role: np.array(
                    [
                        spheres.outline_radius_px(r)
                        for r in spheres.outlines(world, art.diameters, c)
                    ]
                )
                for c in self.cameras
            },
            "seen": {c.role: spheres.seen(world, art.diameters, c) for c in self.cameras},
            "cameras": {c.role: camera_truth(c) for c in self.cameras},
        }
        return frames, truth

    def board_views(
        self, views: int = CALIBRATION_VIEWS, seed: int = CALIBRATION_SEED
    ) -> list[dict[str, np.ndarray]]:
        """Frames by role of ``views`` board poses (board_poses)."""
        noise = np.random.default_rng([seed, 1])
        frames = []
        for k, (R, t) in enumerate(board_poses(self.cameras, views, seed)):
            rad = self.board_radiance(R, t, k)
            frames.append({c.role: exposure(rad[c.role], self.sensor, noise) for c in self.cameras})
        return frames

    def calibrate(
        self, views: int = CALIBRATION_VIEWS, seed: int = CALIBRATION_SEED
    ) -> SessionResult:
        """A "multi" calibration session over ``views`` rendered board views: each camera
        (model "pinhole": k1, k2, tangential, as the lenses are), the pairs, the loop
        closure and the bundle adjustment of all three. The rig's Calibration:
        ``result.rig_calibration()`` (the bundle's; pairwise=True for the pairs')."""
        frames = self.board_views(views, seed)
        shots = {
            c.role: [
                Shot(f"v{k:02d}", f"{c.role}-{k:02d}", f[c.role]) for k, f in enumerate(frames)
            ]
            for c in self.cameras
        }
        sizes = {c.role: (c.intrinsics.width, c.intrinsics.height) for c in self.cameras}
        return run_session(shots, BOARD, "pinhole", "multi", sizes, lambda f, s: None)


def board_poses(
    cameras: Sequence[RigCamera], views: int, seed: int = CALIBRATION_SEED
) -> list[Pose]:
    """``views`` poses (R_world_board, t_world_board) of BOARD, each seen whole by every
    camera (random_board_pose: filling BOARD_FILL of c1's width, 1.6-3.0 m away, tilted up
    to BOARD_TILT_DEG)."""
    rng = np.random.default_rng(seed)
    return [
        random_board_pose(BOARD, list(cameras), rng, BOARD_FILL, BOARD_TILT_DEG)
        for _ in range(views)
    ]


def _board_window(cam: RigCamera, R: np.ndarray, t: np.ndarray, margin_px: int = 12) -> Window:
    """The window of ``cam``'s image holding the printed board (its outline sampled along
    its edges, through the lens) and a margin."""
    x0, x1, y0, y1 = BOARD.bounds()
    s = np.linspace(0.0, 1.0, 65)
    edge = np.vstack(
        [
            np.column_stack([x0 + s * (x1 - x0), np.full_like(s, y0)]),
            np.column_stack([x0 + s * (x1 - x0), np.full_like(s, y1)]),
            np.column_stack([np.full_like(s, x0), y0 + s * (y1 - y0)]),
            np.column_stack([np.full_like(s, x1), y0 + s * (y1 - y0)]),
        ]
    )
    world = np.column_stack([edge, np.zeros(len(edge))]) @ R.T + t
    px = project_points(cam.world_to_cam(world), cam.intrinsics)
    W, H = cam.intrinsics.width, cam.intrinsics.height
    left = max(int(np.floor(px[:, 0].min())) - margin_px, 0)
    top = max(int(np.floor(px[:, 1].min())) - margin_px, 0)
    right = min(int(np.ceil(px[:, 0].max())) + margin_px + 1, W)
    bottom = min(int(np.ceil(px[:, 1].max())) + margin_px + 1, H)
    return left, top, right - left, bottom - top


def _frame(cam: RigCamera, level: float, parts: list[tuple[Window, np.ndarray]]) -> Radiance:
    """A full frame (H, W, 1) float32 of the uniform ``level`` with windows pasted on."""
    W, H = cam.intrinsics.width, cam.intrinsics.height
    image = np.full((H, W, 1), level, dtype=np.float32)
    for (x, y, w, h), part in parts:
        image[y : y + h, x : x + w, 0] = part
    return Radiance(image, np.broadcast_to(np.float32(np.nan), (H, W)))


def own_cell(scale: float = 1.0, art: Artefact | None = None) -> SphereCell:
    """The ray caster's cell at ``scale`` of the paper's 5472 x 3648 (1.0: full)."""
    cams = spheres.rig(scale)
    art = art or default_artefact()

    def render_spheres(world: np.ndarray, seed: int) -> dict[str, Radiance]:
        return {
            c.role: spheres.artefact_radiance(world, art.diameters, c, WINDOW_MARGIN_PX)
            for c in cams
        }

    def render_board(R: np.ndarray, t: np.ndarray, view: int) -> dict[str, Radiance]:
        out = {}
        for c in cams:
            window = _board_window(c, R, t)
            key = {
                "name": "own-sphere-board",
                "board": BOARD,
                "R": R,
                "t": t,
                "cam": c,
                "window": window,
                "supersample": BOARD_SUPERSAMPLE,
            }

            def make(c: RigCamera = c, window: Window = window) -> Radiance:
                scene = board_scene(BOARD, R, t)
                cam = spheres.window_camera(c, window)
                return render_radiance(scene, cam, supersample=BOARD_SUPERSAMPLE)

            part = cached_radiance(key, make).image[:, :, 0]
            out[c.role] = _frame(c, BOARD_BACKGROUND, [(window, part)])
        return out

    return SphereCell("own renderer", cams, art, SENSOR, render_spheres, render_board)


@dataclass(frozen=True, eq=False)
class _Lens:
    """A real lens rendered by Mitsuba: the camera, its covering distortion-free camera and
    its rays (to map its pixels onto the covering film)."""

    cam: RigCamera
    cover: RigCamera
    rays: RayGrid


def _seed(seed: int, *more: int) -> int:
    """A 32-bit Mitsuba seed for (seed, more...), leaving room for render_window's offsets."""
    state = np.random.SeedSequence([seed, *more]).generate_state(1)[0]
    return int(state) % (2**32 - 2**26)


def _through(
    mi: Any,
    lens: _Lens,
    window: Window,
    key: dict,
    shapes: Callable[[], dict],
    spp: int,
    depth: int,
    seed: int,
    tile_px: int = BOARD_TILE_PX,
) -> np.ndarray:
    """Mitsuba's radiance (h, w) of the window of the real lens's image: the covering
    camera's film window about it, path traced in tiles (cached under ``key``), resampled."""
    where = pathtraced.lens_map(lens.cam, lens.cover, window, lens.rays)
    src = pathtraced.source_window(where, lens.cover)
    full = {
        **key,
        "cam": lens.cover,
        "film_window": src,
        "spp": spp,
        "max_depth": depth,
        "seed": seed,
    }

    def make() -> Radiance:
        film = pathtraced.render_window(mi, shapes(), lens.cover, src, spp, depth, seed, tile_px)
        return Radiance(film[:, :, None], np.full(film.shape, np.nan))

    film = cached_radiance(full, make).image[:, :, 0]
    return pathtraced.through_lens(film, src, where)


def mitsuba_cell(
    scale: float = 1.0,
    spp: int = SPP,
    board_spp: int = BOARD_SPP,
    art: Artefact | None = None,
) -> SphereCell:
    """Mitsuba's cell at ``scale`` (1.0: full), the rig's real lenses (distortion
    included), the spheres path traced with ``spp`` samples per pixel in windows about
    each, the boards with ``board_spp``."""
    mi = pathtraced.load()
    cams = spheres.rig(scale)
    art = art or default_artefact()
    lenses = {c.role: _Lens(c, pathtraced.covering(c), RayGrid(c.intrinsics)) for c in cams}
    radii = art.diameters / 2

    def render_spheres(world: np.ndarray, seed: int) -> dict[str, Radiance]:
        pathtraced.load()  # another cell may have set another variant since
        key = {
            "name": "mitsuba-sphere",
            "scene": pathtraced.SPHERE_VERSION,
            "centres": world,
            "radii": radii,
            "look": (
                pathtraced.SPHERE_ALBEDO,
                pathtraced.SPHERE_SKY,
                pathtraced.SPHERE_LIGHT,
                pathtraced.SPHERE_BACKGROUND,
            ),
        }
        # each sphere's window of each lens, and where its pixels lie on the covering film
        plan = []
        for c in cams:
            lens = lenses[c.role]
            for w in spheres.crop_windows(world, art.diameters, c, WINDOW_MARGIN_PX):
                if w is not None:
                    where = pathtraced.lens_map(c, lens.cover, w, lens.rays)
                    plan.append((c.role, w, where, pathtraced.source_window(where, lens.cover)))
        films = [(lenses[role].cover, src) for role, _, _, src in plan]
        key |= {"films": films, "spp": spp, "max_depth": SPHERE_DEPTH, "seed": seed}

        def make() -> Radiance:
            shapes = pathtraced.sphere_shapes(mi, world, radii, cams)
            parts = pathtraced.render_batch(mi, shapes, films, spp, SPHERE_DEPTH, _seed(seed))
            flat = np.concatenate([p.ravel() for p in parts])  # one file per triplet
            return Radiance(flat[:, None, None], np.full((flat.size, 1), np.nan))

        flat = cached_radiance(key, make).image.ravel()
        ends = np.cumsum([w * h for _, (_, _, w, h) in films])
        parts: dict[str, list[tuple[Window, np.ndarray]]] = {c.role: [] for c in cams}
        for (role, w, where, src), film in zip(plan, np.split(flat, ends[:-1]), strict=True):
            image = pathtraced.through_lens(film.reshape(src[3], src[2]), src, where)
            parts[role].append((w, image))
        return {c.role: _frame(c, pathtraced.SPHERE_BACKGROUND, parts[c.role]) for c in cams}

    def render_board(R: np.ndarray, t: np.ndarray, view: int) -> dict[str, Radiance]:
        pathtraced.load()
        out = {}
        for k, c in enumerate(cams):
            lens = lenses[c.role]
            window = _board_window(c, R, t)
            key = {"name": "mitsuba-sphere-board", "board": BOARD, "R": R, "t": t}

            def shapes(lens: _Lens = lens) -> dict:
                board = pathtraced.Board(BOARD, R, t)
                return pathtraced.board_shapes(mi, [board], lens.cover, BOARD_BACKGROUND)

            part = _through(
                mi,
                lens,
                window,
                key,
                shapes,
                board_spp,
                BOARD_DEPTH,
                _seed(CALIBRATION_SEED, view, k),
            )
            out[c.role] = _frame(c, BOARD_BACKGROUND, [(window, part)])
        return out

    return SphereCell("Mitsuba 3", cams, art, SENSOR, render_spheres, render_board)


# ---------------------------------------------------------------------------------------
# how far a calibration lies from the truth


def calibration_errors(
    cal: Calibration, cameras: Sequence[RigCamera]
) -> dict[str, dict[str, float]]:
    """By role: f_ppm (fx against the truth), cx_px, cy_px, lens_px (the largest distance
    between where the calibration and the truth put a pixel's ray, reprojected with the
    true intrinsics, over the image: intrinsics and distortion together); by further
    camera also rot_deg, t_mm (its pose in c1's frame) and baseline_mm."""
    truth = true_calibration(cameras)
    out: dict[str, dict[str, float]] = {}
    for c in cameras:
        K, K0 = cal.cameras[c.role].camera_matrix, c.intrinsics.camera_matrix
        W, H = c.intrinsics.width, c.intrinsics.height
        gx, gy = np.meshgrid(np.linspace(0, W - 1, 28), np.linspace(0, H - 1, 19))
        px = np.column_stack([gx.ravel(), gy.ravel()])
        ray = np.column_stack([undistort_points(px, cal.cameras[c.role]), np.ones(len(px))])
        back = project_points(ray, c.intrinsics)
        e = {
            "f_ppm": float((K[0, 0] / K0[0, 0] - 1) * 1e6),
            "cx_px": float(K[0, 2] - K0[0, 2]),
            "cy_px": float(K[1, 2] - K0[1, 2]),
            "lens_px": float(np.linalg.norm(back - px, axis=1).max()),
        }
        if c.role in truth.poses:
            R, t = cal.pose(c.role)
            R0, t0 = truth.pose(c.role)
            e["rot_deg"] = rotation_angle_deg(R @ R0.T)
            e["t_mm"] = float(np.linalg.norm(t - t0))
            e["baseline_mm"] = float(np.linalg.norm(t) - np.linalg.norm(t0))
        out[c.role] = e
    return out


def calibration_report(result: SessionResult, cameras: Sequence[RigCamera]) -> str:
    """The session's RMS per camera, the bundle's, the pairwise loop closure and how far the
    bundle's (and the pairwise) rig lies from the truth, as lines of text."""
    lines = [
        "  per camera RMS px: "
        + ", ".join(f"{r} {c.calibration.rms:.3f}" for r, c in result.cameras.items())
    ]
    if result.bundle is not None:
        lines.append(f"  bundle RMS px: {result.bundle.rms:.3f} over {result.bundle.shots} shots")
    if result.loop is not None:
        lines.append(f"  loop closure: {result.loop[0]:.4f} deg, {result.loop[1]:.3f} mm")
    lines.append(f"  verdict: {result.verdict}")
    for label, pairwise in (("bundle", False), ("pairwise", True)):
        if label == "bundle" and result.bundle is None:
            continue
        errors = calibration_errors(result.rig_calibration(pairwise=pairwise), cameras)
        for role, e in errors.items():
            text = (
                f"f {e['f_ppm']:+.0f} ppm, cx {e['cx_px']:+.2f} px, cy {e['cy_px']:+.2f} px, "
                f"lens {e['lens_px']:.2f} px"
            )
            if "rot_deg" in e:
                text += (
                    f"; pose {e['rot_deg']:.4f} deg, {e['t_mm']:.3f} mm "
                    f"(baseline {e['baseline_mm']:+.3f} mm)"
                )
            lines.append(f"  {label} {role}: {text}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# a robot's path


def homogeneous(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _inverse(T: np.ndarray) -> np.ndarray:
    return homogeneous(T[:3, :3].T, -T[:3, :3].T @ T[:3, 3])


@dataclass(frozen=True)
class RobotErrors:
    """How far a robot's attained TCP pose lies from the commanded one, in its base frame:
    a systematic error that depends on the commanded pose alone (the same on every visit:
    ISO 9283's accuracy), an offset of sigma ``systematic_mm`` per axis plus a linear field
    of ``gradient_mm_per_m`` per metre (a kinematic model's errors), and an orientation
    error of ``systematic_deg`` per axis; and a random error per visit (repeatability) of
    ``repeat_mm`` and ``repeat_deg`` per axis."""

    systematic_mm: float = 0.12
    gradient_mm_per_m: float = 0.1
    systematic_deg: float = 0.01
    repeat_mm: float = 0.02
    repeat_deg: float = 0.002


@dataclass(frozen=True, eq=False)
class RobotPath:
    """A robot's stops with the artefact, as the benchmark takes them.

    T_world_base (4, 4): the robot's base in the world (c1's frame); T_art_tcp (4, 4): the
    TCP in the artefact's frame, so that T_base_tcp = T_base_world @ T_world_art @
    T_art_tcp. Per stop k: pose_ids[k] the commanded pose it visits (repeated stops share
    one), t_image_s[k] when the three cameras exposed (mid-exposure), commanded[k] and
    attained[k] (R_world_art, t_world_art): what the robot was told and what the artefact
    truly did (the images show the attained one), tcp_commanded[k], tcp_attained[k]
    (T_base_tcp, 4 x 4). log (N, 8): the robot's TCP log, rows (t s, x, y, z mm, qw, qx, qy,
    qz) in the base frame, the commanded pose (what the controller reports) at 10 Hz while
    it stands at a stop (and, with moving rows, between them); log_stop (N,): the stop of
    each row (-1 while moving)."""

    T_world_base: np.ndarray
    T_art_tcp: np.ndarray
    pose_ids: np.ndarray
    t_image_s: np.ndarray
    commanded: list[Pose]
    attained: list[Pose]
    tcp_commanded: np.ndarray
    tcp_attained: np.ndarray
    log: np.ndarray
    log_stop: np.ndarray
    errors: RobotErrors

    @property
    def poses(self) -> list[Pose]:
        """The attained artefact poses, to render."""
        return self.attained

    def path_error(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot's true path error per stop: the TCP's attained position less the
        commanded one (S, 3) mm, in the base frame, and the angle (S,) deg between their
        orientations."""
        d = self.tcp_attained[:, :3, 3] - self.tcp_commanded[:, :3, 3]
        ang = np.array(
            [
                rotation_angle_deg(a[:3, :3] @ c[:3, :3].T)
                for a, c in zip(self.tcp_attained, self.tcp_commanded, strict=True)
            ]
        )
        return d, ang


def robot_base(cameras: Sequence[RigCamera] | None = None) -> np.ndarray:
    """T_world_base: a robot standing 3.2 m in front of the cameras and 0.5 m to the left,
    its base 1.7 m below their axis, its Z up, its X horizontal at 45 degrees to their
    axis (a line along X runs away from them and across their view)."""
    eye, right, down, a = _axes(list(cameras or spheres.rig()))
    z = -down
    x = (a + right) / np.sqrt(2)
    x -= (x @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    origin = eye + 3200.0 * a - 500.0 * right + 1700.0 * down
    return homogeneous(np.column_stack([x, y, z]), origin)


def tool_offset(offset_mm: float = 150.0) -> np.ndarray:
    """T_art_tcp: the TCP ``offset_mm`` behind the artefact's origin along its normal
    (the artefact's +Z faces the cameras; the flange holds it from behind), its axes the
    artefact's."""
    return homogeneous(np.eye(3), np.array([0.0, 0.0, -offset_mm]))


def _line_poses(
    n: int,
    rng: np.random.Generator,
    art: Artefact,
    cams: list[RigCamera],
    base: np.ndarray,
    step_mm: float,
) -> list[Pose]:
    """The paper's path: stops ``step_mm`` apart along the base's -X at one orientation."""
    x = base[:3, 0]
    for _ in range(3000):
        start = bench_poses(1, rng, art, cams)[0]
        R, t0 = start
        # the line through the drawn pose, placed so that it is the line's middle
        ts = [t0 + (0.5 * (n - 1) - k) * step_mm * x for k in range(n)]
        poses = [(R, t) for t in ts]
        if all(clear_view(art, p, cams) for p in (poses[0], poses[-1])) and all(
            clear_view(art, p, cams) for p in poses
        ):
            return poses
    raise RuntimeError(f"no line of {n} stops {step_mm} mm apart stays in all views")


def _wrist_poses(
    n: int, rng: np.random.Generator, art: Artefact, cams: list[RigCamera]
) -> list[Pose]:
    """A smooth path with turning wrists (as cells.spheres.trajectory): an arc about a
    point 2.3-2.7 m away, the artefact's normal swinging up to 25 degrees off the cameras'
    axis and its long axis turning through up to 40 degrees."""
    eye, right, down, a = _axes(cams)
    for _ in range(3000):
        centre = eye + rng.uniform(2300, 2700) * a
        amp = rng.uniform([150, 40, 200], [350, 120, 450])
        phase = rng.uniform(0, 2 * np.pi)
        spin0, turn = rng.uniform(-15, 15), rng.uniform(-40, 40)
        base = _facing(art, cams)
        poses = []
        for k in range(n):
            u = k / max(n - 1, 1)
            t = (
                centre
                + amp[0] * np.cos(np.pi * u) * right
                + amp[1] * np.sin(2 * np.pi * u) * down
                + amp[2] * (u - 0.5) * a
            )
            tilt = np.deg2rad(25.0 * abs(np.sin(np.pi * u + phase)))
            spin = np.deg2rad(spin0 + turn * u)
            poses.append((_oriented(base, -a, spin, tilt, phase + 2.0 * u), t))
        if all(clear_view(art, p, cams) for p in poses):
            return poses
    raise RuntimeError(f"no wrist path of {n} stops stays in all views")


def _quaternions(R: np.ndarray) -> np.ndarray:
    """(N, 4) scalar-first unit quaternions (w >= 0) of rotations R (N, 3, 3)."""
    q = Rotation.from_matrix(R).as_quat()  # scalar last
    q = np.column_stack([q[:, 3], q[:, :3]])
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def path(
    n_stops: int,
    rng: np.random.Generator,
    kind: Literal["line", "wrists"] = "line",
    repeats: int = 1,
    step_mm: float = 70.0,
    errors: RobotErrors | None = None,
    art: Artefact | None = None,
    cameras: Sequence[RigCamera] | None = None,
    moving_rows: bool = False,
    speed_mm_s: float = 250.0,
    dwell_s: float = 2.0,
) -> RobotPath:
    """A robot path of ``n_stops`` commanded poses, visited ``repeats`` times in turn
    (ISO 9283's cycles: repeats >= 10 for repeatability), so n_stops * repeats stops.

    kind "line": the paper's path, stops ``step_mm`` apart along the robot's -X at a fixed
    orientation (their middle a bench_poses pose); "wrists": a smooth arc with turning
    wrists. Every attained stop keeps all spheres whole in all three views (clear_view).
    The robot moves at ``speed_mm_s`` (at least 1 s a move), settles 0.5 s, the cameras
    expose 450 ms from then on (t_image_s: mid-exposure) and it stands ``dwell_s`` in all;
    the log has a row every 0.1 s while it stands (moving_rows: also while it moves, the
    commanded motion interpolated). The commanded poses are exact; the attained ones carry
    ``errors`` (RobotErrors())."""
    art = art or default_artefact()
    cams = list(cameras or spheres.rig())
    errors = errors or RobotErrors()
    base = robot_base(cams)
    tcp = tool_offset()
    targets = (
        _line_poses(n_stops, rng, art, cams, base, step_mm)
        if kind == "line"
        else _wrist_poses(n_stops, rng, art, cams)
    )
    base_world = _inverse(base)
    cmd_tcp = np.array([base_world @ homogeneous(R, t) @ tcp for R, t in targets])
    # the systematic error of each commanded pose: an offset and a linear field over the
    # base frame (about the path's middle), and an orientation error
    offset = rng.normal(0.0, errors.systematic_mm, 3)
    gradient = rng.normal(0.0, errors.gradient_mm_per_m / 1000.0, (3, 3))
    middle = cmd_tcp[:, :3, 3].mean(axis=0)
    spin = rng.normal(0.0, np.deg2rad(errors.systematic_deg), (n_stops, 3))
    ids = np.tile(np.arange(n_stops), repeats)
    att_tcp, commanded, attained = [], [], []
    for i in ids:
        T = cmd_tcp[i]
        dp = offset + gradient @ (T[:3, 3] - middle) + rng.normal(0.0, errors.repeat_mm, 3)
        dr = spin[i] + rng.normal(0.0, np.deg2rad(errors.repeat_deg), 3)
        A = homogeneous(Rotation.from_rotvec(dr).as_matrix() @ T[:3, :3], T[:3, 3] + dp)
        att_tcp.append(A)
        commanded.append(targets[i])
        W = base @ A @ _inverse(tcp)
        attained.append((W[:3, :3], W[:3, 3]))
    for p in attained:
        if not clear_view(art, p, cams):
            raise RuntimeError("an attained stop left the views: the robot's errors are too large")
    # timing: move, settle 0.5 s, expose 450 ms, stand dwell_s in all
    t_image, rows, row_stop = [], [], []
    clock = 0.0
    previous = None
    for k, i in enumerate(ids):
        T = cmd_tcp[i]
        if previous is not None:
            dist = float(np.linalg.norm(T[:3, 3] - previous[:3, 3]))
            move = max(dist / speed_mm_s, 1.0)
            if moving_rows:
                key = Rotation.from_matrix(np.array([previous[:3, :3], T[:3, :3]]))
                slerp = Slerp([0.0, 1.0], key)
                for s in np.arange(np.ceil(clock * 10) / 10, clock + move, 0.1):
                    u = (s - clock) / move
                    p = previous[:3, 3] + u * (T[:3, 3] - previous[:3, 3])
                    rows.append((s, p, slerp([u]).as_matrix()[0]))
                    row_stop.append(-1)
            clock += move
        arrive = clock
        t_image.append(arrive + 0.5 + 0.225)
        for s in np.arange(np.ceil(arrive * 10 - 1e-9) / 10, arrive + dwell_s, 0.1):
            rows.append((s, T[:3, 3], T[:3, :3]))
            row_stop.append(k)
        clock = arrive + dwell_s
        previous = T
    quats = _quaternions(np.array([r[2] for r in rows]))
    log = np.column_stack(
        [
            np.round([r[0] for r in rows], 3) + 0.0,
            np.round(np.array([r[1] for r in rows]), 3),
            np.round(quats, 7),
        ]
    )
    return RobotPath(
        base,
        tcp,
        ids,
        np.array(t_image),
        commanded,
        attained,
        cmd_tcp[ids],
        np.array(att_tcp),
        log,
        np.array(row_stop),
        errors,
    )


# ---------------------------------------------------------------------------------------
# smoke check


def smoke(seed: int = 7) -> None:
    """One pose, one triplet per renderer: the spheres' projected radii (px), the render
    time and (Mitsuba) its noise against the own renderer's frame."""
    rng = np.random.default_rng(seed)
    cells = [own_cell(), mitsuba_cell()]
    pose = bench_poses(1, rng)[0]
    art = cells[0].artefact
    d = np.linalg.norm(pose[1] - _axes(cells[0].cameras)[0])
    print(f"pose: {d:.0f} mm from the cameras; diameters {art.diameters.astype(int).tolist()}")
    for cell in cells:
        frames, truth = cell.capture(*pose, seed)
        print(f"{cell.name}: radiance of the triplet {cell.render_s[-1]:.1f} s")
        for role, frame in frames.items():
            r = truth["outline_radius_px"][role]
            print(f"  {role} {frame.shape} {frame.dtype}: radii px {np.round(r, 1).tolist()}")
