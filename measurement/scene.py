"""What a measurement reconstructed, for the 3D view: points (coloured by their feature or
each its own colour), fitted curves, planes and spheres, deviations from nominal, coordinate
frames, trajectories and the cameras, in one frame (mm). Arrays are stored read-only, as
float32 or float64 (colours as uint8)."""

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


def _frozen_arrays(item: "DataclassInstance", shapes: dict[str, tuple[int, ...]]) -> None:
    """Each array field of ``item`` as a read-only array of the given shape (-1: any)."""
    for f in fields(item):
        value = getattr(item, f.name)
        if not isinstance(value, np.ndarray) and f.name not in shapes:
            continue
        if value is None:
            continue
        a = np.array(value)
        if f.name == "colours":
            a = a.astype(np.uint8)
        elif a.dtype not in (np.float32, np.float64):  # float32 kept: a large cloud's half
            a = a.astype(np.float64)
        want = shapes[f.name]
        if a.ndim != len(want) or any(w not in (-1, n) for w, n in zip(want, a.shape, strict=True)):
            raise ValueError(f"{type(item).__name__}.{f.name}: shape {a.shape}, not {want}")
        a.flags.writeable = False
        object.__setattr__(item, f.name, a)


@dataclass(frozen=True, eq=False)
class ScenePoints:
    """Reconstructed points (N, 3) mm in the scene frame; ``feature``: the measured feature
    they belong to (its pass/fail colours them), or None."""

    name: str
    points: np.ndarray
    feature: str | None = None
    colours: np.ndarray | None = None  # (N, 3) uint8 RGB, one per point, over the feature's

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"points": (-1, 3), "colours": (len(self.points), 3)})


@dataclass(frozen=True, eq=False)
class SceneCurve:
    """A fitted line segment or circle as a polyline (K, 3) mm in the scene frame."""

    name: str
    points: np.ndarray
    feature: str | None = None

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"points": (-1, 3)})


@dataclass(frozen=True, eq=False)
class ScenePlane:
    """A fitted or reference plane: centre (3,), unit normal (3,), side lengths (2,) mm, the
    first along the scene's X as it lies in the plane (Y for a plane facing X)."""

    name: str
    centre: np.ndarray
    normal: np.ndarray
    size: tuple[float, float]
    feature: str | None = None

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"centre": (3,), "normal": (3,)})
        object.__setattr__(self, "size", (float(self.size[0]), float(self.size[1])))


@dataclass(frozen=True, eq=False)
class SceneDeviation:
    """Where a feature should be (nominal (3,)) and where it was measured (measured (3,))."""

    name: str
    nominal: np.ndarray
    measured: np.ndarray
    feature: str | None = None

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"nominal": (3,), "measured": (3,)})


@dataclass(frozen=True, eq=False)
class SceneCamera:
    """A camera of the measurement: ``x_scene = R_scene_cam @ x_cam + t_scene_cam`` (mm)."""

    role: str
    R_scene_cam: np.ndarray
    t_scene_cam: np.ndarray
    camera_matrix: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"R_scene_cam": (3, 3), "t_scene_cam": (3,), "camera_matrix": (3, 3)})


@dataclass(frozen=True, eq=False)
class SceneSphere:
    """A fitted sphere (a tracking target's ball): centre (3,) mm, radius mm."""

    name: str
    centre: np.ndarray
    radius: float
    feature: str | None = None

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"centre": (3,)})


@dataclass(frozen=True, eq=False)
class SceneFrame:
    """A coordinate frame (a part's, a target's pose): ``x_scene = R_scene_frame @ x_frame +
    t_scene_frame``; axes drawn ``axis_mm`` long."""

    name: str
    R_scene_frame: np.ndarray
    t_scene_frame: np.ndarray
    axis_mm: float = 10.0

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"R_scene_frame": (3, 3), "t_scene_frame": (3,)})


@dataclass(frozen=True, eq=False)
class SceneTrajectory:
    """A path through the scene (a tracked target's centre): points (K, 3) mm in time order,
    times_s (K,) when each was taken, or None."""

    name: str
    points: np.ndarray
    times_s: np.ndarray | None = None
    feature: str | None = None

    def __post_init__(self) -> None:
        _frozen_arrays(self, {"points": (-1, 3), "times_s": (len(self.points),)})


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
    spheres: tuple[SceneSphere, ...] = ()
    frames: tuple[SceneFrame, ...] = ()
    trajectories: tuple[SceneTrajectory, ...] = ()
