"""A job's Scene3D and feature results -> viser scene nodes.

The scene is drawn in millimetres, as measured (node positions are the stored values); the
initial camera's clipping planes are set for that size. Node paths: /job/{id}/points/{name},
.../curves/{name}, .../planes/{name}, .../spheres/{name}, .../frames/{name},
.../trajectories/{name}, .../cameras/{role}/frustum, .../labels/{feature},
.../deviations/{name}/{nominal,measured,arrow}.
"""

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import viser
import viser.transforms as vtf

from measurement.scene import Scene3D, SceneCurve, SceneDeviation, ScenePoints

PASS = (34, 150, 70)
FAIL = (210, 40, 40)
NOT_MEASURED = (230, 150, 20)  # drawn where it should be, at nominal
NEUTRAL = (60, 120, 200)  # no tolerance, or no feature
PLANE = (110, 130, 160)
NOMINAL = (120, 120, 120)
CAMERA = (40, 40, 40)
OTHER_LABEL_LINES = 8
FULL_LABELS = 4  # more elements than this get one-line labels
VISER_FOV_RAD = math.radians(75.0)  # the viewer camera's vertical field of view (viser's default)
FRAME_CAMERAS_WITHIN = 5.0  # extents: nearer cameras are framed in the start view
FRUSTUM_CORNERS = np.array([[x, y, 1.0] for x in (-0.7, 0.7) for y in (-0.5, 0.5)])
LABEL_ALL = 12


@dataclass(frozen=True)
class FeatureMark:
    """A job's result for one feature, as the scene shows it."""

    name: str
    measured: float | None
    unit: str
    passed: bool | None
    decision: str | None = None  # conforms, does_not_conform, not_proven, not_measured

    @property
    def colour(self) -> tuple[int, int, int]:
        if self.measured is None:
            return NOT_MEASURED
        return NEUTRAL if self.passed is None else (PASS if self.passed else FAIL)

    @property
    def result(self) -> str:
        """The value and verdict: "0.0030 mm PASS", or "NOT MEASURED"."""
        if self.measured is None:
            return "NOT MEASURED"
        verdict = "" if self.passed is None else (" PASS" if self.passed else " FAIL")
        return f"{self.measured:.4f} {self.unit}{verdict}"

    @property
    def text(self) -> str:
        joint = ":" if self.measured is None else " ="
        return f"{self.name}{joint} {self.result}"


@dataclass(frozen=True)
class SceneView:
    """Everything the 3D view of one job shows."""

    job_id: int
    scene: Scene3D
    features: Mapping[str, FeatureMark]

    @property
    def root(self) -> str:
        return f"/job/{self.job_id}"

    def colour(self, feature: str | None) -> tuple[int, int, int]:
        mark = self.features.get(feature) if feature else None
        return NEUTRAL if mark is None else mark.colour


def add_scene(scene: viser.SceneApi, view: SceneView) -> None:
    """The static part of the view: points, curves, planes, cameras and labels."""
    s, root = view.scene, view.root
    extent = _extent(view)
    scene.add_frame(root, axes_length=extent / 10, axes_radius=extent / 500)
    scene.add_label(
        f"{root}/origin", f"{s.frame} frame: X red, Y green, Z blue", font_screen_scale=0.6
    )
    for p in s.points:
        mark = view.features.get(p.feature) if p.feature else None
        missing = mark is not None and mark.measured is None  # drawn at nominal: large
        scene.add_point_cloud(
            f"{root}/points/{p.name}",
            np.asarray(p.points, dtype=np.float32),
            view.colour(p.feature) if p.colours is None else p.colours,
            point_size=extent / (40 if missing else 250),
            precision="float32",  # float16 rounds 512.3 mm to 512.5 mm
            point_shape="circle",
        )
    for c in s.curves:
        _add_polyline(scene, f"{root}/curves/{c.name}", c.points, view.colour(c.feature), 3.0)
    for plane in s.planes:
        _add_plane(
            scene,
            f"{root}/planes/{plane.name}",
            plane.centre,
            plane.normal,
            plane.size,
            view,
            plane.feature,
        )
    for sphere in s.spheres:
        scene.add_icosphere(
            f"{root}/spheres/{sphere.name}",
            radius=float(sphere.radius),
            color=view.colour(sphere.feature),
            position=sphere.centre,
            opacity=0.8,
        )
    for frame in s.frames:
        scene.add_frame(
            f"{root}/frames/{frame.name}",
            wxyz=vtf.SO3.from_matrix(frame.R_scene_frame).wxyz,
            position=frame.t_scene_frame,
            axes_length=frame.axis_mm,
            axes_radius=frame.axis_mm / 25,
        )
        scene.add_label(f"{root}/frames/{frame.name}/label", frame.name, font_screen_scale=0.7)
    for path in s.trajectories:
        colour = view.colour(path.feature)
        _add_polyline(scene, f"{root}/trajectories/{path.name}", path.points, colour, 2.0)
    for cam in s.cameras:
        fy, cy = cam.camera_matrix[1, 1], cam.height / 2
        distance = float(np.linalg.norm(cam.t_scene_cam - _centre(view)))
        node = f"{root}/cameras/{cam.role}"
        scene.add_frame(
            node,
            wxyz=vtf.SO3.from_matrix(cam.R_scene_cam).wxyz,
            position=cam.t_scene_cam,
            axes_length=extent / 20,
            axes_radius=extent / 800,
        )
        scene.add_camera_frustum(
            f"{node}/frustum",
            fov=2 * math.atan2(cy, fy),
            aspect=cam.width / cam.height,
            scale=0.08 * distance,
            color=CAMERA,
            thickness=2.0,
            thickness_units="screen",
        )
        scene.add_label(f"{node}/label", cam.role, font_screen_scale=0.7)
    _add_labels(scene, view, extent)
    _set_camera_direction(scene, view)


def _add_polyline(
    scene: viser.SceneApi,
    node: str,
    points: np.ndarray,
    colour: tuple[int, int, int],
    thickness_px: float,
) -> None:
    """Points (K, 3) joined in order; nothing for fewer than two."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) >= 2:
        scene.add_line_segments(
            node,
            np.stack([pts[:-1], pts[1:]], axis=1),
            colour,
            thickness=thickness_px,
            thickness_units="screen",
        )


def add_deviations(scene: viser.SceneApi, view: SceneView, factor: float) -> None:
    """Nominal and measured positions with arrows; the deviation drawn ``factor`` x longer."""
    root, extent = view.root, _extent(view)
    for d in view.scene.deviations:
        shown = exaggerated(d, factor)
        node = f"{root}/deviations/{d.name}"
        colour = view.colour(d.feature)
        scene.add_icosphere(
            f"{node}/nominal", radius=extent / 150, color=NOMINAL, position=d.nominal, opacity=0.6
        )
        scene.add_icosphere(f"{node}/measured", radius=extent / 150, color=colour, position=shown)
        if np.linalg.norm(shown - d.nominal) > 0:
            scene.add_arrows(
                f"{node}/arrow",
                np.array([[d.nominal, shown]]),
                colour,
                shaft_radius=extent / 600,
                head_radius=extent / 250,
                head_length=extent / 100,
            )


def exaggerated(d: SceneDeviation, factor: float) -> np.ndarray:
    """(3,) mm: where the measured position is drawn, the deviation scaled by ``factor``."""
    return d.nominal + factor * (d.measured - d.nominal)


def default_exaggeration(view: SceneView) -> float:
    """A 1-2-5 factor that draws the largest deviation at about 5 % of the scene's size."""
    largest = max(
        (float(np.linalg.norm(d.measured - d.nominal)) for d in view.scene.deviations),
        default=0.0,
    )
    if largest <= 0:
        return 1.0
    raw = 0.05 * _extent(view) / largest
    decade = 10 ** math.floor(math.log10(raw))
    nice = max(m * decade for m in (1, 2, 5) if m * decade <= raw)
    return float(min(max(nice, 1.0), 1000.0))


def _add_plane(
    scene: viser.SceneApi,
    name: str,
    centre: np.ndarray,
    normal: np.ndarray,
    size: tuple[float, float],
    view: SceneView,
    feature: str | None,
) -> None:
    # size[0] along the scene's X as it lies in the plane (Y for a plane facing X)
    n = normal / np.linalg.norm(normal)
    axis = np.array([1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u = axis - (axis @ n) * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    a, b = size[0] / 2, size[1] / 2
    corners = [centre + sa * a * u + sb * b * v for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    scene.add_mesh_simple(
        name,
        np.array(corners, dtype=np.float32),
        np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
        color=PLANE if feature is None else view.colour(feature),
        opacity=0.35,
        side="double",
        cast_shadow=False,
        receive_shadow=False,
    )


def _add_labels(scene: viser.SceneApi, view: SceneView, extent: float) -> None:
    """A label per feature at the centre of its elements (features whose centres coincide,
    such as a hole's position and diameter, share one label); the features without elements
    in one label beside the scene, toleranced first and at most OTHER_LABEL_LINES of them.
    A job of more than LABEL_ALL features labels only the toleranced ones (the panel's table
    has them all); more than FULL_LABELS elements get one line each."""
    features = view.features
    if len(features) > LABEL_ALL:
        features = {n: m for n, m in features.items() if m.passed is not None}
    placed: dict[str, list[np.ndarray]] = {}
    for feature, pts in _feature_points(view):
        placed.setdefault(feature, []).append(pts)
    lift = _up(view) * extent / 15
    anchors: list[tuple[str, np.ndarray, list[FeatureMark]]] = []
    for name, mark in features.items():
        if name in placed:
            position = np.vstack(placed[name]).mean(axis=0) + lift
            near = [a for a in anchors if np.linalg.norm(a[1] - position) < extent / 100]
            if near:
                near[0][2].append(mark)
            else:
                anchors.append((name, position, [mark]))
    compact = len(anchors) > FULL_LABELS
    for first, position, marks in anchors:
        text = _short_label(marks) if compact else _label_text(marks)
        scene.add_label(f"{view.root}/labels/{first}", text, position=position)
    others = sorted(
        (m for n, m in features.items() if n not in placed), key=lambda m: m.passed is None
    )
    if others:
        lines = [m.text for m in others[:OTHER_LABEL_LINES]]
        if len(others) > OTHER_LABEL_LINES:
            lines.append(f"... {len(others) - OTHER_LABEL_LINES} more in the table")
        # in front of the scene's nearest low corner, clear of the elements' labels
        lo = np.vstack([pts for _, pts in _feature_points(view)] or [np.zeros((1, 3))]).min(0)
        where = lo + _front(view) * extent / 8
        scene.add_label(f"{view.root}/labels/other features", "\n".join(lines), position=where)


def _short_label(marks: list[FeatureMark]) -> str:
    """One line for an element among many (a hole of an array), so labels do not overlap: its
    name and its worst result, naming the features that failed or were not measured (the
    panel's table gives the values)."""
    head = marks[0].name.rpartition(".")[0] or marks[0].name
    missing = [m.name.rpartition(".")[2] for m in marks if m.measured is None]
    failed = [
        m.name.rpartition(".")[2] for m in marks if m.passed is False and m.measured is not None
    ]
    unproven = [m.name.rpartition(".")[2] for m in marks if m.decision == "not_proven"]
    if missing:
        return f"{head} NOT MEASURED"
    if failed:
        return f"{head} FAIL {', '.join(failed)}"
    if unproven:  # within tolerance, but its uncertainty straddles a limit
        return f"{head} NOT PROVEN {', '.join(unproven)}"
    return f"{head} PASS" if all(m.passed for m in marks) else head


def _label_text(marks: list[FeatureMark]) -> str:
    """One feature's text, or for features of one element ("hole_06.position",
    "hole_06.diameter") the element's name over its features' short lines."""
    heads = {m.name.rpartition(".")[0] for m in marks}
    if len(marks) == 1 or len(heads) != 1 or "" in heads:
        return "\n".join(m.text for m in marks)
    return "\n".join([heads.pop(), *(m.text.partition(".")[2] for m in marks)])


def _feature_points(view: SceneView) -> Iterable[tuple[str, np.ndarray]]:
    s = view.scene
    marked: list[ScenePoints | SceneCurve] = [*s.points, *s.curves]
    for p in marked:
        if p.feature is not None:
            yield p.feature, np.asarray(p.points).reshape(-1, 3)
    for d in s.deviations:
        if d.feature is not None:
            yield d.feature, np.asarray(d.measured).reshape(1, 3)


def _all_points(view: SceneView) -> np.ndarray:
    s = view.scene
    drawn: list[ScenePoints | SceneCurve] = [*s.points, *s.curves]
    parts = [np.asarray(p.points).reshape(-1, 3) for p in [*drawn, *s.trajectories]]
    parts += [np.vstack([d.nominal, d.measured]) for d in s.deviations]
    parts += [np.asarray(p.centre).reshape(1, 3) for p in s.planes]
    parts += [np.asarray(p.centre).reshape(1, 3) for p in s.spheres]
    parts += [f.t_scene_frame.reshape(1, 3) for f in s.frames]
    return np.vstack(parts) if parts else np.zeros((1, 3))


def _centre(view: SceneView) -> np.ndarray:
    return _all_points(view).mean(axis=0)


def _extent(view: SceneView) -> float:
    """mm: the size of what was measured (cameras left out), at least 1 mm."""
    pts = _all_points(view)
    sizes = [float(np.ptp(pts, axis=0).max())] + [max(p.size) for p in view.scene.planes]
    return max(max(sizes), 1.0)


def _up(view: SceneView) -> np.ndarray:
    """(3,) the scene axis that points most towards the cameras (+Z without cameras)."""
    if not view.scene.cameras:
        return np.array([0.0, 0.0, 1.0])
    towards = np.mean([c.t_scene_cam for c in view.scene.cameras], axis=0) - _centre(view)
    axis = int(np.argmax(np.abs(towards)))
    up = np.zeros(3)
    up[axis] = np.sign(towards[axis]) or 1.0
    return up


def _front(view: SceneView) -> np.ndarray:
    """(3,) unit direction, across ``up``, from which the view starts: the scene's X (or Y
    when up is X) then runs to the viewer's right."""
    up = _up(view)
    side = np.cross([1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0], up)
    return side / np.linalg.norm(side)


def _set_camera_direction(scene: viser.SceneApi, view: SceneView) -> None:
    x, y, z = (float(v) for v in _up(view))
    scene.set_up_direction((x, y, z))


@dataclass(frozen=True, eq=False)
class CameraStart:
    """Where a viewer's camera starts (mm) and its clipping planes."""

    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    near: float
    far: float


def initial_camera(view: SceneView, fov_rad: float = VISER_FOV_RAD) -> CameraStart:
    """A three-quarter view that holds the measured part and, where they stand within
    FRAME_CAMERAS_WITHIN extents of it, the cameras with their frustums (a camera far above
    a small part would shrink the part to a speck: it is then left out of the frame); the
    clipping planes reach the cameras."""
    centre, extent, up = _centre(view), _extent(view), _up(view)
    reach = max(
        [extent] + [float(np.linalg.norm(c.t_scene_cam - centre)) for c in view.scene.cameras]
    )
    shown = [_all_points(view)]
    if reach <= FRAME_CAMERAS_WITHIN * extent:
        for c in view.scene.cameras:  # the camera and its frustum's far corners
            depth = 0.08 * float(np.linalg.norm(c.t_scene_cam - centre))
            corners = c.t_scene_cam + depth * FRUSTUM_CORNERS @ np.asarray(c.R_scene_cam).T
            shown += [c.t_scene_cam[None], corners]
    pts = np.vstack([p.reshape(-1, 3) for p in shown])
    look_at = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = max(float(np.linalg.norm(pts - look_at, axis=1).max()), extent / 2)
    direction = 0.55 * up + 0.65 * _front(view)
    eye = look_at + direction / np.linalg.norm(direction) * radius / math.sin(fov_rad / 2)
    return CameraStart(eye, look_at, up, near=extent / 1000, far=20 * (reach + radius))
