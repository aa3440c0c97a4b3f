"""Scene primitives that rays can hit: textured planes, boxes, capped cylinders, spheres.

Each primitive has a pose (R_world_obj, t_world_obj: object frame -> world) and answers
``intersect(origin, dirs) -> (t, radiance)`` for rays from one origin, in world mm.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Pattern = Callable[[np.ndarray], np.ndarray]
"""Plane coordinates (N, 2) mm -> radiance (N, C)."""

_EYE = np.eye(3)


def _to_local(
    R: np.ndarray, t: np.ndarray, origin: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World origin (3,) and directions (N, 3) -> object frame."""
    return (origin - t) @ R, d @ R


def constant(*value: float) -> Pattern:
    v = np.asarray(value, dtype=np.float64)
    return lambda xy: np.broadcast_to(v, (len(xy), v.size))


@dataclass(frozen=True, eq=False)
class Plane:
    """The plane z = 0 of its frame, bounded by ``extent`` (xmin, xmax, ymin, ymax) or not.

    height: optional deviation from flatness (plane coords -> mm along +z), e.g. a printed
    target that does not lie flat; found by fixed-point iteration along the ray.
    see_through_nan: where the pattern returns NaN the plane is transparent (a cut-out).
    """

    pattern: Pattern
    R_world_obj: np.ndarray = field(default_factory=lambda: _EYE)
    t_world_obj: np.ndarray = field(default_factory=lambda: np.zeros(3))
    extent: tuple[float, float, float, float] | None = None
    height: Callable[[np.ndarray], np.ndarray] | None = None
    channels: int = 1
    see_through_nan: bool = False

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o, d = _to_local(self.R_world_obj, self.t_world_obj, origin, dirs)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[2] / d[:, 2]
            xy = o[:2] + t[:, None] * d[:, :2]
            if self.height is not None:
                for _ in range(4):
                    t = (self.height(xy) - o[2]) / d[:, 2]
                    xy = o[:2] + t[:, None] * d[:, :2]
        ok = np.isfinite(t) & (t > 0)
        if self.extent is not None:
            x0, x1, y0, y1 = self.extent
            ok &= (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
        value = np.zeros((len(t), self.channels))
        if ok.any():
            value[ok] = self.pattern(xy[ok])
        if self.see_through_nan:
            hole = np.isnan(value).any(axis=1)
            ok &= ~hole
            value[hole] = 0.0
        return np.where(ok, t, np.inf), value


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box [-half, +half] in its frame. inside=True: seen from within (a room).

    face_pattern(face index 0..5, face coords (N, 2) mm) -> radiance (N, C); faces are
    -x, +x, -y, +y, -z, +z.
    """

    half_size: tuple[float, float, float]
    face_pattern: Callable[[int, np.ndarray], np.ndarray]
    R_world_obj: np.ndarray = field(default_factory=lambda: _EYE)
    t_world_obj: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inside: bool = False
    channels: int = 1

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o, d = _to_local(self.R_world_obj, self.t_world_obj, origin, dirs)
        h = np.asarray(self.half_size)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - o) / d
            t2 = (h - o) / d
        t_lo = np.minimum(t1, t2)
        t_hi = np.maximum(t1, t2)
        near = np.nanmax(t_lo, axis=1)
        far = np.nanmin(t_hi, axis=1)
        t = far if self.inside else near
        axis = np.nanargmin(t_hi, axis=1) if self.inside else np.nanargmax(t_lo, axis=1)
        ok = (near <= far) & (t > 0)
        value = np.zeros((len(t), self.channels))
        p = o + t[:, None] * d
        for a in range(3):
            for side in (0, 1):
                sel = ok & (axis == a) & ((p[:, a] > 0) == bool(side))
                if sel.any():
                    uv = np.delete(p[sel], a, axis=1)
                    value[sel] = self.face_pattern(2 * a + side, uv)
        return np.where(ok, t, np.inf), value


@dataclass(frozen=True, eq=False)
class Cylinder:
    """Capped cylinder of ``radius`` around its frame's z axis, from z = 0 to z = height."""

    radius: float
    height: float
    value: tuple[float, ...]
    R_world_obj: np.ndarray = field(default_factory=lambda: _EYE)
    t_world_obj: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def channels(self) -> int:
        return len(self.value)

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o, d = _to_local(self.R_world_obj, self.t_world_obj, origin, dirs)
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
        c = o[0] ** 2 + o[1] ** 2 - self.radius**2
        disc = b * b - 4 * a * c
        best = np.full(len(d), np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.sqrt(np.where(disc >= 0, disc, np.nan))
            for t in ((-b - root) / (2 * a), (-b + root) / (2 * a)):
                z = o[2] + t * d[:, 2]
                good = (t > 0) & (z >= 0) & (z <= self.height)
                best = np.where(good & (t < best), t, best)
            for zc in (0.0, self.height):
                t = (zc - o[2]) / d[:, 2]
                xy = o[:2] + t[:, None] * d[:, :2]
                good = (t > 0) & ((xy**2).sum(axis=1) <= self.radius**2)
                best = np.where(good & (t < best), t, best)
        value = np.tile(np.asarray(self.value, dtype=np.float64), (len(d), 1))
        return best, value


@dataclass(frozen=True, eq=False)
class Sphere:
    """A sphere; shading mixes a Lambertian term (light from ``light_dir``) into its albedo."""

    centre: np.ndarray
    radius: float
    value: tuple[float, ...]
    shading: float = 0.0
    light_dir: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @property
    def channels(self) -> int:
        return len(self.value)

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        oc = origin - self.centre
        b = dirs @ oc
        c = oc @ oc - self.radius**2
        disc = b * b - c
        with np.errstate(invalid="ignore"):
            t = -b - np.sqrt(disc)
        ok = (disc >= 0) & (t > 0)
        value = np.tile(np.asarray(self.value, dtype=np.float64), (len(t), 1))
        if self.shading > 0 and ok.any():
            normal = (oc + t[ok, None] * dirs[ok]) / self.radius
            light = np.asarray(self.light_dir) / np.linalg.norm(self.light_dir)
            lambert = np.clip(normal @ light, 0, 1)
            value[ok] *= (1 - self.shading) + self.shading * lambert[:, None]
        return np.where(ok, t, np.inf), value
