"""Paper 002: a pipe flange with a coloured interface ring, tilted at known angles, 0.5-3 m in
front of a fixed-baseline stereo camera, against a textured wall.

What a scene holds beyond the flange (FlangeSpec): the interface's size (the ring's outer
diameter; the ring, the face and the bore scale with it), uneven light between the two
cameras (each frame's own gain, falling off across it), the loading arm crossing part of the
ring (a dark bar just in front of the flange), a second ring-coloured object in view (a solid
plate: a distractor that is not an annulus), and a lateral offset of the flange (to push the
ring over the image border).

A scene is laid out once (flange_scene) and drawn by either renderer: the ray caster here
(capture, flange_capture), where the bore is a dark disc on the face, and Mitsuba
(measurement.synthetic.pathtraced.flange_shapes), where it is an open pipe.

World frame = the left camera's frame (X right, Y down, Z forward). Colours are RGB
radiance; frames come out BGR.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from measurement.camera import project_points, undistort_points
from measurement.synthetic.cameras import RigCamera, SensorSpec, make_intrinsics
from measurement.synthetic.capture import Capture, camera_truth, exposure, image_points
from measurement.synthetic.patterns import noise_texture
from measurement.synthetic.render import Radiance, Scene, render_radiance
from measurement.synthetic.sensor import SensorModel
from measurement.synthetic.surfaces import Pattern, Plane, constant

SENSOR = SensorSpec(1280, 960, 3.75)
INTERFACE_DIAMETER = 250.0  # mm, the ring's outer diameter unless a scene says otherwise
# the flange of a 250 mm interface (mm); FlangeSize scales them for any other
FACE_RADIUS = 150.0
BORE_RADIUS = 90.0
RING = (105.0, 125.0)  # the coloured interface ring, inner and outer radius, mm
BORE_DEPTH = 200.0  # the pipe behind the bore (Mitsuba draws it; the caster draws a disc)
THICKNESS = 20.0  # the flange's rim (Mitsuba only)
RING_RGB = (0.85, 0.25, 0.1)
BORE_RGB = (0.03, 0.03, 0.03)
BAR_RGB = (0.12, 0.12, 0.12)  # the loading arm: dark grey
WALL_BEHIND_MM = 1500.0
# the bar's plane lies this many ring radii in front of the face: near enough that, for all
# parallax between the views, each hides 15-25 % of the ring (0.5-3 m, tilts up to 30 deg)
BAR_GAP = 0.3
BAR_HIDES_DEG = 36.0  # the bar hides the ring's mid-line within +-36 deg of its right: 20 %
LIGHT_GRADIENT = 0.25  # of a gain's shortfall below 1: +-10 % across the frame at gain 0.6
_FACE_CAMERA = Rotation.from_euler("x", 180, degrees=True)
FACE_CAMERA = _FACE_CAMERA.as_matrix()  # a plane's frame with its +Z towards the camera


def rig(
    baseline_mm: float = 120.0, scale: float = 1.0, psf_sigma_px: float = 0.8
) -> tuple[RigCamera, RigCamera]:
    intr = make_intrinsics(
        SENSOR,
        6.0,
        dist_coeffs=(-0.05, 0.02, 0.0, 0.0, 0.0),
        principal_offset_px=(4.0, -3.0),
        scale=scale,
    )
    left = RigCamera("left", intr, np.eye(3), np.zeros(3), psf_sigma_px)
    right = RigCamera("right", intr, np.eye(3), np.array([baseline_mm, 0.0, 0.0]), psf_sigma_px)
    return left, right


def flange_pose(
    distance_mm: float,
    tilt_x_deg: float,
    tilt_y_deg: float,
    offset_mm: tuple[float, float] = (0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_flange, t_world_flange): the face centre at ``distance_mm`` on the left
    optical axis, moved sideways by ``offset_mm`` (X, Y), facing the camera (its +Z towards
    it), tilted about X then Y."""
    tilt = Rotation.from_euler("xy", [tilt_x_deg, tilt_y_deg], degrees=True)
    return (tilt * _FACE_CAMERA).as_matrix(), np.array([*offset_mm, distance_mm])


@dataclass(frozen=True)
class FlangeSpec:
    """One scene: the flange's distance and tilts (flange_pose), its interface's diameter,
    the bar and the plate or not, each camera's share of the light (left, right) and the
    flange's sideways offset (mm)."""

    distance_mm: float
    tilt_x_deg: float
    tilt_y_deg: float
    interface_diameter_mm: float = INTERFACE_DIAMETER
    occluder: bool = False
    distractor: bool = False
    light_gains: tuple[float, float] = (1.0, 1.0)
    offset_mm: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class FlangeSize:
    """The flange's dimensions (mm) for an interface ring of outer diameter
    ``interface_diameter_mm``: those of the 250 mm one, scaled."""

    interface_diameter_mm: float = INTERFACE_DIAMETER

    @property
    def scale(self) -> float:
        return self.interface_diameter_mm / INTERFACE_DIAMETER

    @property
    def ring(self) -> tuple[float, float]:
        return (RING[0] * self.scale, RING[1] * self.scale)

    @property
    def face_radius(self) -> float:
        return FACE_RADIUS * self.scale

    @property
    def bore_radius(self) -> float:
        return BORE_RADIUS * self.scale

    @property
    def bore_depth(self) -> float:
        return BORE_DEPTH * self.scale

    @property
    def thickness(self) -> float:
        return THICKNESS * self.scale


@dataclass(frozen=True, eq=False)
class Panel:
    """A flat rectangle of one colour: its frame (R_world, centre; +Z towards the camera)
    and its half sizes (mm) along the frame's X and Y."""

    R_world: np.ndarray
    centre: np.ndarray
    half_mm: tuple[float, float]
    rgb: tuple[float, float, float]

    def corners(self) -> np.ndarray:
        """(4, 3) world corners, around the rectangle."""
        hx, hy = self.half_mm
        local = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return local @ self.R_world.T + self.centre

    def surface(self) -> Plane:
        hx, hy = self.half_mm
        return Plane(
            constant(*self.rgb), self.R_world, self.centre, extent=(-hx, hx, -hy, hy), channels=3
        )


@dataclass(frozen=True, eq=False)
class FlangeScene:
    """A scene laid out, as either renderer draws it: the flange's pose and size, its face's
    and the wall's textures (plane mm -> RGB), the wall's depth (world Z, square to it), and
    the bar and the plate where the spec asks for them."""

    spec: FlangeSpec
    size: FlangeSize
    R_world_flange: np.ndarray
    t_world_flange: np.ndarray
    wall_z_mm: float
    face_texture: Pattern
    wall_texture: Pattern
    occluder: Panel | None = None
    distractor: Panel | None = None

    def face(self, xy: np.ndarray) -> np.ndarray:
        """The face as the caster draws it (face mm -> RGB): texture, ring, the bore a dark
        disc, NaN (see-through) beyond the face."""
        r = np.hypot(xy[:, 0], xy[:, 1])
        v = self.face_texture(xy)
        v[(r >= self.size.ring[0]) & (r <= self.size.ring[1])] = RING_RGB
        v[r < self.size.bore_radius] = BORE_RGB
        v[r > self.size.face_radius] = np.nan
        return v

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Flange-frame points (N, 3) -> world."""
        return points @ self.R_world_flange.T + self.t_world_flange

    def circle(self, radius: float, z: float = 0.0, n: int = 720) -> np.ndarray:
        """(n, 3) world points on a circle about the flange's axis, ``z`` in front of the face."""
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return self.to_world(
            np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)])
        )


def flange_scene(
    spec: FlangeSpec, cams: Sequence[RigCamera], rng: np.random.Generator
) -> FlangeScene:
    """The scene of ``spec`` laid out for the rig ``cams`` (left first); ``rng`` draws the
    textures and the plate's place."""
    R, t = flange_pose(spec.distance_mm, spec.tilt_x_deg, spec.tilt_y_deg, spec.offset_mm)
    size = FlangeSize(spec.interface_diameter_mm)
    scene = FlangeScene(
        spec,
        size,
        R,
        t,
        spec.distance_mm + WALL_BEHIND_MM,
        noise_texture(rng, 8.0, mean=0.55, contrast=0.25, channels=3),
        noise_texture(rng, 40.0, mean=0.45, contrast=0.4, channels=3),
    )
    if spec.occluder:
        scene = replace(scene, occluder=_bar(scene, cams))
    if spec.distractor:
        scene = replace(scene, distractor=_plate(scene, cams, rng))
    return scene


def _bar(scene: FlangeScene, cams: Sequence[RigCamera]) -> Panel:
    """The loading arm: a bar parallel to the face, BAR_GAP ring radii in front of it, that
    from midway between the cameras hides the ring's mid-line within BAR_HIDES_DEG of the
    ring's right (and the face beyond it), from below the ring to far above it."""
    r_in, r_out = scene.size.ring
    gap = BAR_GAP * r_out
    eye = (np.mean([c.t_world_cam for c in cams], axis=0) - scene.t_world_flange) @ (
        scene.R_world_flange
    )

    def lifted(q: np.ndarray) -> np.ndarray:
        """Where the line of sight from the eye to face point q meets the bar's plane."""
        return q + (eye[:2] - q) * gap / eye[2]

    hidden_from = np.cos(np.radians(BAR_HIDES_DEG)) * (r_in + r_out) / 2
    lo = lifted(np.array([hidden_from, -1.6 * r_out]))
    hi = lifted(np.array([1.3 * r_out, 4.0 * r_out]))
    centre = scene.to_world(np.array([[*(lo + hi) / 2, gap]]))[0]
    half = (hi - lo) / 2
    return Panel(scene.R_world_flange, centre, (float(half[0]), float(half[1])), BAR_RGB)


def _keep_out(scene: FlangeScene) -> list[np.ndarray]:
    """World points of each convex thing the plate stays clear of: the flange (its face's
    edge in front and behind, the pipe's far end), the bar."""
    s = scene.size
    flange = [
        scene.circle(s.face_radius),
        scene.circle(s.face_radius, -s.thickness),
        scene.circle(s.bore_radius, -s.bore_depth),
    ]
    bar = [] if scene.occluder is None else [scene.occluder.corners()]
    return [np.vstack(flange), *bar]


def _clear(plate: Panel, keep_out: list[np.ndarray], cams: Sequence[RigCamera]) -> bool:
    """Whether every camera sees all of the plate, a margin inside its frame, and its image
    (grown by that margin) clear of the convex hull of each of ``keep_out``'s images."""
    for cam in cams:
        w, h = cam.intrinsics.width, cam.intrinsics.height
        margin = 0.03 * w
        p_cam = cam.world_to_cam(plate.corners())
        if (p_cam[:, 2] <= 0).any():
            return False
        px = project_points(p_cam, cam.intrinsics)
        if px.min() < margin or (px.max(axis=0) > np.array([w, h]) - 1 - margin).any():
            return False
        mid = px.mean(axis=0)
        grown = mid + (px - mid) * (1 + margin / np.linalg.norm(px - mid, axis=1))[:, None]
        for points in keep_out:
            k_cam = cam.world_to_cam(points)
            k = project_points(k_cam[k_cam[:, 2] > 0], cam.intrinsics).astype(np.float32)
            overlap, _ = cv2.intersectConvexConvex(grown.astype(np.float32), cv2.convexHull(k))
            if overlap > 0:
                return False
    return True


def _plate(scene: FlangeScene, cams: Sequence[RigCamera], rng: np.random.Generator) -> Panel:
    """The distractor: a ring-coloured square plate (side: the ring's outer radius) facing
    the camera, where both cameras see all of it clear of the flange and the bar: beside the
    flange at its depth where there is room, else on the wall; one of the places that fit,
    at random."""
    left = cams[0]
    w, h = left.intrinsics.width, left.intrinsics.height
    u, v = np.meshgrid(np.linspace(0.08, 0.92, 11) * (w - 1), np.linspace(0.1, 0.9, 9) * (h - 1))
    rays = undistort_points(np.column_stack([u.ravel(), v.ravel()]), left.intrinsics)
    keep_out = _keep_out(scene)
    half = scene.size.ring[1] / 2
    for z in (scene.t_world_flange[2], scene.wall_z_mm - 1.0):  # just in front of the wall
        centres = np.column_stack([rays * z, np.full(len(rays), z)]) @ left.R_world_cam.T
        fits = [
            plate
            for c in centres + left.t_world_cam
            if _clear(plate := Panel(FACE_CAMERA, c, (half, half), RING_RGB), keep_out, cams)
        ]
        if fits:
            return fits[rng.integers(len(fits))]
    raise ValueError("no room for the distractor in both images: the flange fills the view")


def _hidden_fraction(scene: FlangeScene, bar: Panel, cam: RigCamera) -> float:
    """The share of the ring's mid-line that ``bar`` hides from ``cam``."""
    ring = scene.circle(sum(scene.size.ring) / 2)
    o = (cam.t_world_cam - bar.centre) @ bar.R_world
    d = (ring - cam.t_world_cam) @ bar.R_world
    s = -o[2] / d[:, 2]  # along the line of sight, 0 at the camera, 1 at the ring
    hit = o[:2] + s[:, None] * d[:, :2]
    inside = (np.abs(hit) <= np.array(bar.half_mm)).all(axis=1) & (s > 0) & (s < 1)
    return float(inside.mean())


def truth(scene: FlangeScene, cams: Sequence[RigCamera]) -> dict:
    """The scene's exact truth, JSON-ready: the cameras, the flange's centre, normal and
    plane (world), its dimensions, and where the bar and the plate are."""
    spec, size = scene.spec, scene.size
    R, t = scene.R_world_flange, scene.t_world_flange
    normal = R[:, 2]
    out: dict = {
        "scene": "flange",
        "cameras": {c.role: camera_truth(c) for c in cams},
        "distance_mm": spec.distance_mm,
        "tilt_deg": [spec.tilt_x_deg, spec.tilt_y_deg],
        "offset_mm": list(spec.offset_mm),
        "centre_world_mm": t.tolist(),
        "centre_px": {c.role: image_points(c, t[None])[0] for c in cams},
        "normal_world": normal.tolist(),
        "plane_world": [*normal.tolist(), float(-normal @ t)],
        "interface_diameter_mm": spec.interface_diameter_mm,
        "ring_radii_mm": list(size.ring),
        "face_radius_mm": size.face_radius,
        "bore_radius_mm": size.bore_radius,
        "light_gains": list(spec.light_gains),
    }
    if scene.occluder is not None:
        out["occluder"] = {
            "corners_world_mm": scene.occluder.corners().tolist(),
            "ring_hidden_fraction": {
                c.role: _hidden_fraction(scene, scene.occluder, c) for c in cams
            },
        }
    if scene.distractor is not None:
        out["distractor"] = {
            "corners_world_mm": scene.distractor.corners().tolist(),
            "centre_px": {c.role: image_points(c, scene.distractor.centre[None])[0] for c in cams},
        }
    return out


def caster_scene(scene: FlangeScene) -> Scene:
    """The scene as the ray caster's surfaces."""
    F = scene.size.face_radius
    flange = Plane(
        scene.face,
        scene.R_world_flange,
        scene.t_world_flange,
        extent=(-F, F, -F, F),
        channels=3,
        see_through_nan=True,
    )
    wall = Plane(scene.wall_texture, np.eye(3), np.array([0.0, 0.0, scene.wall_z_mm]), channels=3)
    panels = [p.surface() for p in (scene.occluder, scene.distractor) if p is not None]
    return Scene([flange, wall, *panels], background=(0.0, 0.0, 0.0))


def radiance(scene: FlangeScene, cam: RigCamera) -> Radiance:
    """The ray caster's radiance of the scene (every pixel area-sampled: textures)."""
    return render_radiance(caster_scene(scene), cam, supersample=2, adaptive=False)


def light_gain(cam: RigCamera, gain: float) -> np.ndarray:
    """(1, W, 1) the camera's share of the light over its frame: ``gain`` at the centre,
    LIGHT_GRADIENT of its shortfall below 1 more on the left and less on the right (the
    darker camera's light comes from one side); 1 throughout at gain 1."""
    u = np.linspace(-1.0, 1.0, cam.intrinsics.width)
    return (gain * (1.0 - LIGHT_GRADIENT * (1.0 - gain) * u))[None, :, None]


def frames(
    scene: FlangeScene,
    cams: Sequence[RigCamera],
    radiances: Mapping[str, Radiance],
    sensor: SensorModel,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """Each camera's frame (BGR) of its radiance under its share of the light
    (spec.light_gains, in the order of ``cams``)."""
    out = {}
    for cam, gain in zip(cams, scene.spec.light_gains, strict=True):
        rad = radiances[cam.role]
        out[cam.role] = exposure(
            Radiance(rad.image * light_gain(cam, gain), rad.depth), sensor, rng
        )
    return out


def capture(
    spec: FlangeSpec,
    cams: tuple[RigCamera, RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
) -> Capture:
    """The ray caster's stereo capture of ``spec``, with its truth and depth maps."""
    scene = flange_scene(spec, cams, rng)
    rads = {c.role: radiance(scene, c) for c in cams}
    return Capture(
        frames(scene, cams, rads, sensor, rng),
        truth(scene, cams),
        depth={role: rad.depth for role, rad in rads.items()},
    )


def flange_capture(
    distance_mm: float,
    tilt_x_deg: float,
    tilt_y_deg: float,
    cams: tuple[RigCamera, RigCamera],
    sensor: SensorModel,
    rng: np.random.Generator,
    *,
    interface_diameter_mm: float = INTERFACE_DIAMETER,
    light_gains: tuple[float, float] = (1.0, 1.0),
    occluder: bool = False,
    distractor: bool = False,
    offset_mm: tuple[float, float] = (0.0, 0.0),
) -> Capture:
    """capture() of the FlangeSpec these arguments make."""
    spec = FlangeSpec(
        distance_mm,
        tilt_x_deg,
        tilt_y_deg,
        interface_diameter_mm,
        occluder,
        distractor,
        light_gains,
        offset_mm,
    )
    return capture(spec, cams, sensor, rng)
