"""Paper 003: a coded artefact of 11 white spheres on a robot, tracked by three cameras.

Diameters come from {35, 40, 60} mm and centre spacings from {225, 240, ..., 300} mm; every
window of three neighbouring spheres (two diameters' neighbours and the two spacings
between them) is unique, so any visible triplet names its spheres. World frame: camera c1 at
the origin looking along +Z; the artefact moves through a volume about 3 m in front.

A sphere's image is its tangent cone's section (``outline``): the spheres are all there is
before a uniform background, so a frame can be rendered sphere by sphere in windows about
their outlines (``artefact_radiance``), the same frame as a full render, for 20 MP frames.
"""

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.camera import CameraIntrinsics, project_points
from measurement.synthetic.cameras import ACA5472, RigCamera, look_at, make_intrinsics
from measurement.synthetic.capture import Capture, camera_truth, image_points, shoot
from measurement.synthetic.render import Radiance, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Sphere

DIAMETERS = (35.0, 40.0, 60.0)
SPACINGS = tuple(225.0 + 15.0 * k for k in range(6))
BASELINES = (528.7865, 391.4946, 507.9919)  # |c1c2|, |c1c3|, |c2c3| from the paper, mm
# what the ray caster draws: white spheres shaded by a light from the cameras' side (upper
# right in the images) before a dark background
BACKGROUND = 0.08
ALBEDO = 0.9
SHADING = 0.4
LIGHT_DIR = (0.3, -0.5, -1.0)  # towards the light
OUTLINE_POINTS = 180


@dataclass(frozen=True, eq=False)
class Artefact:
    """Sphere centres (11, 3) mm in the artefact frame and diameters (11,) mm."""

    centres: np.ndarray
    diameters: np.ndarray

    def triplets(self) -> list[tuple[float, ...]]:
        """(d_i, s_i, d_i+1, s_i+1, d_i+2) for each window of three spheres."""
        s = np.linalg.norm(np.diff(self.centres, axis=0), axis=1)
        d = self.diameters
        return [
            (d[i], round(s[i], 6), d[i + 1], round(s[i + 1], 6), d[i + 2])
            for i in range(len(d) - 2)
        ]


def coded_artefact(rng: np.random.Generator, n: int = 11) -> Artefact:
    """Spheres along a planar zigzag; redrawn until every triplet is unique and no two
    non-neighbouring spheres come closer than 150 mm."""
    for _ in range(1000):
        d = rng.choice(DIAMETERS, n)
        s = rng.choice(SPACINGS, n - 1)
        heading, p = 0.0, np.zeros(2)
        pts = [p.copy()]
        for k in range(n - 1):
            heading += np.deg2rad(rng.uniform(60, 110)) * (1 if k % 2 else -1)
            p = p + s[k] * np.array([np.cos(heading), np.sin(heading)])
            pts.append(p.copy())
        xy = np.array(pts) - np.mean(pts, axis=0)
        centres = np.column_stack([xy, np.zeros(n)])
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2)
        far = ~np.eye(n, dtype=bool) & (np.abs(np.subtract.outer(range(n), range(n))) > 1)
        art = Artefact(centres, d)
        if gaps[far].min() > 150 and len(set(art.triplets())) == n - 2:
            return art
    raise RuntimeError("could not draw a uniquely coded artefact")


def rig(
    scale: float = 1.0, target_distance_mm: float = 3000.0, psf_sigma_px: float = 0.8
) -> list[RigCamera]:
    """Three cameras with the paper's baselines, in a plane, all aimed at one point."""
    a, b, c = BASELINES
    x3 = (a * a + b * b - c * c) / (2 * a)
    positions = [
        np.zeros(3),
        np.array([a, 0.0, 0.0]),
        np.array([x3, -np.sqrt(b * b - x3 * x3), 0.0]),
    ]
    aim = np.array([a / 2, -150.0, target_distance_mm])
    intr = make_intrinsics(
        ACA5472, 12.0, dist_coeffs=(-0.08, 0.05, 0.0002, 0.0001, 0.0), scale=scale
    )
    cams = []
    for k, pos in enumerate(positions):
        R, t = look_at(pos, aim, np.array([0.0, -1.0, 0.0]))
        cams.append(RigCamera(f"c{k + 1}", intr, R, t, psf_sigma_px))
    return cams


def trajectory(
    n_poses: int, rng: np.random.Generator, centre: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R_world_art, t_world_art) along a smooth robot path: an arc with turning wrists."""
    poses = []
    for k in range(n_poses):
        u = k / max(n_poses - 1, 1)
        t = centre + np.array(
            [400 * np.cos(np.pi * u), 150 * np.sin(2 * np.pi * u), 300 * (u - 0.5)]
        )
        R = Rotation.from_euler(
            "xyz",
            [-90 + 25 * np.sin(np.pi * u), 20 * (u - 0.5), 40 * u + rng.uniform(-3, 3)],
            degrees=True,
        )
        poses.append((R.as_matrix(), t))
    return poses


def artefact_capture(
    art: Artefact,
    R_world_art: np.ndarray,
    t_world_art: np.ndarray,
    cams: list[RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
) -> Capture:
    world = art.centres @ R_world_art.T + t_world_art
    frames, _ = shoot(artefact_scene(world, art.diameters), cams, sensor, rng)
    return Capture(
        frames,
        {
            "scene": "sphere_artefact",
            "cameras": {c.role: camera_truth(c) for c in cams},
            "diameters_mm": art.diameters.tolist(),
            "centres_artefact_mm": art.centres.tolist(),
            "R_world_artefact": R_world_art.tolist(),
            "t_world_artefact": t_world_art.tolist(),
            "centres_world_mm": world.tolist(),
            "centres_px": {c.role: image_points(c, world) for c in cams},
        },
    )


def artefact_scene(centres_world: np.ndarray, diameters: np.ndarray) -> Scene:
    """The ray caster's scene: the spheres (world centres (N, 3), diameters (N,) mm)."""
    spheres = [
        Sphere(c, d / 2, (ALBEDO,), shading=SHADING, light_dir=LIGHT_DIR)
        for c, d in zip(centres_world, diameters, strict=True)
    ]
    return Scene(spheres, background=(BACKGROUND,))


def outline(
    cam: RigCamera, centre_world: np.ndarray, radius: float, n: int = OUTLINE_POINTS
) -> np.ndarray:
    """The sphere's image outline, (n, 2) pixels (lens distortion applied): the circle where
    the cone from the camera's centre touches the sphere, projected. NaN if the camera's
    centre is inside the sphere or the sphere is not wholly in front of the camera."""
    c = cam.world_to_cam(np.asarray(centre_world, dtype=np.float64)[None])[0]
    d = float(np.linalg.norm(c))
    if d <= radius or c[2] <= radius:
        return np.full((n, 2), np.nan)
    u = c / d
    e1 = np.cross(u, [0.0, 1.0, 0.0] if abs(u[1]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rim_centre = c * (1 - radius**2 / d**2)
    rho = radius * np.sqrt(1 - radius**2 / d**2)
    rim = rim_centre + rho * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2))
    return project_points(rim, cam.intrinsics)


def outlines(
    centres_world: np.ndarray, diameters: np.ndarray, cam: RigCamera, n: int = OUTLINE_POINTS
) -> np.ndarray:
    """Every sphere's outline in ``cam``: (N, n, 2) pixels."""
    return np.stack(
        [outline(cam, c, d / 2, n) for c, d in zip(centres_world, diameters, strict=True)]
    )


def outline_radius_px(points: np.ndarray) -> float:
    """The radius of the circle with an outline's area (points (n, 2) around it)."""
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return float(np.sqrt(area / np.pi))


def inside_image(points: np.ndarray, cam: RigCamera, margin_px: float = 0.0) -> bool:
    """Whether an outline (n, 2) lies wholly in the image, ``margin_px`` from its border."""
    w, h = cam.intrinsics.width, cam.intrinsics.height
    return bool(
        np.isfinite(points).all()
        and (points >= margin_px).all()
        and (points[:, 0] <= w - 1 - margin_px).all()
        and (points[:, 1] <= h - 1 - margin_px).all()
    )


def occlusions(
    centres_world: np.ndarray, diameters: np.ndarray, cam: RigCamera, gap_px: float = 0.0
) -> np.ndarray:
    """(N, N) bool: [i, j] when sphere j, nearer the camera, hides part of sphere i, or their
    outlines come closer than ``gap_px`` (at the image's scale, fx): their tangent cones
    meet. Distortion moves outlines but keeps them apart or not."""
    c = cam.world_to_cam(np.asarray(centres_world, dtype=np.float64))
    d = np.linalg.norm(c, axis=1)
    half = np.arcsin(np.clip(np.asarray(diameters) / 2 / d, 0, 1))
    u = c / d[:, None]
    between = np.arccos(np.clip(u @ u.T, -1, 1))
    gap = gap_px / cam.intrinsics.camera_matrix[0, 0]
    meet = between < half[:, None] + half[None] + gap
    np.fill_diagonal(meet, False)
    return meet & (d[None] < d[:, None])


def seen(
    centres_world: np.ndarray,
    diameters: np.ndarray,
    cam: RigCamera,
    margin_px: float = 0.0,
    gap_px: float = 0.0,
) -> np.ndarray:
    """(N,) bool: which spheres ``cam`` sees whole (inside its image, ``margin_px`` from the
    border, and no nearer sphere within ``gap_px`` of its outline)."""
    rims = outlines(centres_world, diameters, cam)
    inside = np.array([inside_image(r, cam, margin_px) for r in rims])
    return inside & ~occlusions(centres_world, diameters, cam, gap_px).any(axis=1)


def crop_windows(
    centres_world: np.ndarray, diameters: np.ndarray, cam: RigCamera, margin_px: int = 32
) -> list[tuple[int, int, int, int] | None]:
    """Per sphere, the window (x, y, w, h) of the image holding its outline and a margin of
    ``margin_px`` (clipped to the image), None where nothing of it is in the image."""
    W, H = cam.intrinsics.width, cam.intrinsics.height
    out: list[tuple[int, int, int, int] | None] = []
    for rim in outlines(centres_world, diameters, cam):
        if not np.isfinite(rim).all():
            out.append(None)
            continue
        x0 = max(int(np.floor(rim[:, 0].min())) - margin_px, 0)
        y0 = max(int(np.floor(rim[:, 1].min())) - margin_px, 0)
        x1 = min(int(np.ceil(rim[:, 0].max())) + margin_px + 1, W)
        y1 = min(int(np.ceil(rim[:, 1].max())) + margin_px + 1, H)
        out.append((x0, y0, x1 - x0, y1 - y0) if x1 > x0 and y1 > y0 else None)
    return out


def window_camera(cam: RigCamera, window: tuple[int, int, int, int]) -> RigCamera:
    """The camera cut to the window (x, y, w, h) of its image: pixel (u, v) of the window is
    pixel (x + u, y + v) of the image, lens distortion and all."""
    x, y, w, h = window
    i = cam.intrinsics
    K = i.camera_matrix.copy()
    K[0, 2] -= x
    K[1, 2] -= y
    return replace(cam, intrinsics=CameraIntrinsics(K, i.dist_coeffs, w, h, i.model))


def artefact_radiance(
    centres_world: np.ndarray,
    diameters: np.ndarray,
    cam: RigCamera,
    margin_px: int = 32,
    supersample: int = 8,
) -> Radiance:
    """The ray caster's radiance (H, W, 1) float32 of the spheres, rendered window by window
    about each sphere's outline (crop_windows) on the uniform background: the full render's
    frame wherever the margin holds the PSF's reach. Depth: not rendered (NaN)."""
    W, H = cam.intrinsics.width, cam.intrinsics.height
    image = np.full((H, W, 1), BACKGROUND, dtype=np.float32)
    scene = artefact_scene(centres_world, diameters)
    # each window is rendered with a frame of the PSF's reach and pasted without it: where
    # windows overlap, a window's edge may cross another sphere's image
    pad = int(np.ceil(4 * cam.psf_sigma_px)) + 2
    for window in crop_windows(centres_world, diameters, cam, margin_px):
        if window is None:
            continue
        x, y, w, h = window
        x0, y0 = max(x - pad, 0), max(y - pad, 0)
        x1, y1 = min(x + w + pad, W), min(y + h + pad, H)
        padded = window_camera(cam, (x0, y0, x1 - x0, y1 - y0))
        rad = render_radiance(scene, padded, supersample=supersample)
        image[y : y + h, x : x + w] = rad.image[y - y0 : y - y0 + h, x - x0 : x - x0 + w]
    return Radiance(image, np.broadcast_to(np.float32(np.nan), (H, W)))
