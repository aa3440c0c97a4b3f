"""What a measurement reconstructed, for the 3D view: points, fitted curves and planes,
deviations from nominal and the cameras, in one frame (mm)."""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScenePoints:
    """Reconstructed points (N, 3) mm in the scene frame; ``feature``: the measured feature
    they belong to (its pass/fail colours them), or None."""

    name: str
    points: np.ndarray
    feature: str | None = None


@dataclass(frozen=True)
class SceneCurve:
    """A fitted line segment or circle as a polyline (K, 3) mm in the scene frame."""

    name: str
    points: np.ndarray
    feature: str | None = None


@dataclass(frozen=True)
class ScenePlane:
    """A fitted or reference plane: centre (3,), unit normal (3,), side lengths (2,) mm, the
    first along the scene's X as it lies in the plane (Y for a plane facing X)."""

    name: str
    centre: np.ndarray
    normal: np.ndarray
    size: tuple[float, float]
    feature: str | None = None


@dataclass(frozen=True)
class SceneDeviation:
    """Where a feature should be (nominal (3,)) and where it was measured (measured (3,))."""

    name: str
    nominal: np.ndarray
    measured: np.ndarray
    feature: str | None = None


@dataclass(frozen=True)
class SceneCamera:
    """A camera of the measurement: ``x_scene = R_scene_cam @ x_cam + t_scene_cam`` (mm)."""

    role: str
    R_scene_cam: np.ndarray
    t_scene_cam: np.ndarray
    camera_matrix: np.ndarray
    width: int
    height: int


@dataclass(frozen=True)
class Scene3D:
    """What a measurement reconstructed, for the 3D view, in one frame named by ``frame``
    (the reference plane's for planar gauging, the part's for stitched measurements)."""

    frame: str
    points: tuple[ScenePoints, ...] = ()
    curves: tuple[SceneCurve, ...] = ()
    planes: tuple[ScenePlane, ...] = ()
    deviations: tuple[SceneDeviation, ...] = ()
    cameras: tuple[SceneCamera, ...] = ()
