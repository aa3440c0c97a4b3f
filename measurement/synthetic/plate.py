"""A perforated metal plate with thickness: the top face, each hole's bore with a chamfer at
its top rim and burrs at its bottom rim, and the plate's outer side faces, shaded by a metal
BRDF under point lights and a sky (measurement.synthetic.shading).

Plate frame: the top face is z = 0, the bottom z = -thickness; the holes' axes run along z.
Seen from above, a hole shows the opening where one can look through it, the part of its
bore (wall) on the side away from the camera, the chamfer between the top face and the bore,
and burrs hanging into the opening at the bottom rim. Only the top rim (where the chamfer
meets the top face, radius + chamfer) lies on the top surface; it is the rim a measurement of
the plate's holes is about.

Light on the bore is shadowed exactly (a light is seen from a point on the bore when the ray
to it leaves the hole through its top without meeting the bore again); the sky a point in the
hole sees is the opening's share of its hemisphere. Light reflected between surfaces inside
a hole is left out (the second renderer, a path tracer, has it).
"""

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.interpolate import RectBivariateSpline
from scipy.spatial import cKDTree

from measurement.synthetic.shading import Lighting, Metal
from measurement.synthetic.surfaces import Pattern, _to_local

_EYE = np.eye(3)
TOP_GRID_MM = 0.5  # the top face's shading varies over tens of mm (GGX alpha >= 0.2)
Bump = tuple[int, float, float, float]
"""(hole index, angle rad, angular width rad, height mm): a triangular change of a rim's
radius over an angle."""


def bump_heights(bumps: tuple[Bump, ...], hole: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(N,) mm the bumps add at points of holes ``hole`` (N,) and angles ``angle`` (N,)."""
    out = np.zeros(len(hole))
    for idx, a0, width, height in bumps:
        on = np.flatnonzero(hole == idx)
        da = (angle[on] - a0 + np.pi) % (2 * np.pi) - np.pi
        out[on] += height * np.clip(1 - np.abs(da) / (width / 2), 0, None)
    return out


@dataclass(frozen=True, eq=False)
class PerforatedPlate:
    """centres (M, 2) and bore radii (M,) mm of the through holes; extent (x0, x1, y0, y1)
    of the plate; chamfer_mm: a 45 degree chamfer at each top rim, that wide and deep;
    nicks: outward bumps of the top rim; burrs: inward bumps of the bottom rim (exit burrs);
    albedo: a factor on the top face's radiance from its coordinates (texture, stains)."""

    centres: np.ndarray
    radii: np.ndarray
    thickness: float
    extent: tuple[float, float, float, float]
    lighting: Lighting
    top: Metal
    bore: Metal
    chamfer_mm: float = 0.0
    nicks: tuple[Bump, ...] = ()
    burrs: tuple[Bump, ...] = ()
    albedo: Pattern | None = None
    R_world_obj: np.ndarray = field(default_factory=lambda: _EYE)
    t_world_obj: np.ndarray = field(default_factory=lambda: np.zeros(3))
    channels: int = 1
    _top_shading: dict[tuple[float, ...], RectBivariateSpline] = field(
        default_factory=dict, compare=False, repr=False
    )

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.centres)

    def _top_radiance(self, eye: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """(N,) radiance towards ``eye`` (world) of top-face points xy (N, 2), the albedo
        aside. The top face is flat and its light smooth (broad highlights): it is shaded once
        per eye on a grid of TOP_GRID_MM and interpolated by bicubic splines."""
        key = tuple(np.round(eye, 9))
        if key not in self._top_shading:
            x0, x1, y0, y1 = self.extent
            gx = np.arange(x0 - TOP_GRID_MM, x1 + 2 * TOP_GRID_MM, TOP_GRID_MM)
            gy = np.arange(y0 - TOP_GRID_MM, y1 + 2 * TOP_GRID_MM, TOP_GRID_MM)
            mx, my = np.meshgrid(gx, gy, indexing="ij")
            points = np.column_stack([mx.ravel(), my.ravel(), np.zeros(mx.size)])
            normals = np.tile([0.0, 0.0, 1.0], (mx.size, 1))
            value = np.zeros((mx.size, 1))
            self._shade(value, np.arange(mx.size), points, normals, self.top, eye, 1.0)
            self._top_shading[key] = RectBivariateSpline(gx, gy, value.reshape(mx.shape))
        return self._top_shading[key].ev(xy[:, 0], xy[:, 1])

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eye = np.asarray(origin, dtype=np.float64)
        o, d = _to_local(self.R_world_obj, self.t_world_obj, eye, dirs)
        n = len(d)
        t_hit = np.full(n, np.inf)
        value = np.zeros((n, 1))
        x0, x1, y0, y1 = self.extent
        lo, hi = np.array([x0, y0, -self.thickness]), np.array([x1, y1, 0.0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
            near, far = np.minimum(t1, t2), np.maximum(t1, t2)
            t_in = np.nanmax(near, axis=1)
            face = np.nanargmax(near, axis=1)
            hit = (t_in <= np.nanmin(far, axis=1)) & (t_in > 0)
        # side faces
        side = np.flatnonzero(hit & (face != 2))
        if side.size:
            normal = np.zeros((side.size, 3))
            normal[np.arange(side.size), face[side]] = -np.sign(d[side, face[side]])
            points = o + t_in[side, None] * d[side]
            self._shade(value, side, points, normal, self.bore, eye, 0.5)
            t_hit[side] = t_in[side]
        # the top face, and rays that enter a hole through it
        top = np.flatnonzero(hit & (face == 2) & (d[:, 2] < 0))
        if top.size:
            self._top(top, o, d, t_in, t_hit, value, eye)
        return t_hit, value

    def _top(
        self,
        rays: np.ndarray,
        o: np.ndarray,
        d: np.ndarray,
        t_in: np.ndarray,
        t_hit: np.ndarray,
        value: np.ndarray,
        eye: np.ndarray,
    ) -> None:
        p = o + t_in[rays, None] * d[rays]
        reach = self.radii.max() + self.chamfer_mm + max((b[3] for b in self.nicks), default=0)
        dist, k = self._tree.query(p[:, :2], k=1, distance_upper_bound=reach * 1.0001)
        near = np.isfinite(dist)
        k = np.where(near, k, 0)
        rel = p[:, :2] - self.centres[k]
        rho = np.hypot(rel[:, 0], rel[:, 1])
        angle = np.arctan2(rel[:, 1], rel[:, 0])
        bore_top = self.radii[k] + self.chamfer_mm
        rim = bore_top + bump_heights(self.nicks, np.where(near, k, -1), angle)
        on_top = ~near | (rho >= rim)
        if on_top.any():
            face = rays[on_top]
            albedo = 1.0 if self.albedo is None else self.albedo(p[on_top, :2])[:, 0]
            value[face, 0] = albedo * self._top_radiance(eye, p[on_top, :2])
            t_hit[face] = t_in[face]
        # a nick: the rim is cut back there, showing a chamfer-like slope at the top
        nick = near & (rho < rim) & (rho >= bore_top)
        if nick.any():
            normal = _chamfer_normal(angle[nick])
            self._shade(value, rays[nick], p[nick], normal, self.bore, eye, 0.75)
            t_hit[rays[nick]] = t_in[rays[nick]]
        inside = near & (rho < bore_top)
        if inside.any():
            self._into_hole(rays[inside], k[inside], o, d, t_in, t_hit, value, eye)

    def _into_hole(
        self,
        rays: np.ndarray,
        k: np.ndarray,
        o: np.ndarray,
        d: np.ndarray,
        t_in: np.ndarray,
        t_hit: np.ndarray,
        value: np.ndarray,
        eye: np.ndarray,
    ) -> None:
        """Rays that enter hole k (per ray) through its top: the chamfer, the bore, a burr at
        the bottom rim, or through (a miss)."""
        c, T = self.chamfer_mm, self.thickness
        r = self.radii[k]
        oc = o[None, :] - np.column_stack([self.centres[k], np.zeros(len(k))])  # hole frame
        dr = d[rays]
        t0 = t_in[rays]
        cand = np.full((len(rays), 3), np.inf)  # chamfer, bore, bottom
        with np.errstate(divide="ignore", invalid="ignore"):
            if c > 0:
                r0 = r + c  # the cone rho = r0 + z for -c <= z <= 0
                A = dr[:, 0] ** 2 + dr[:, 1] ** 2 - dr[:, 2] ** 2
                B = 2 * (oc[:, 0] * dr[:, 0] + oc[:, 1] * dr[:, 1] - (r0 + oc[:, 2]) * dr[:, 2])
                C = oc[:, 0] ** 2 + oc[:, 1] ** 2 - (r0 + oc[:, 2]) ** 2
                root = np.sqrt(B * B - 4 * A * C)
                for t in ((-B - root) / (2 * A), (-B + root) / (2 * A)):
                    z = oc[:, 2] + t * dr[:, 2]
                    ok = (t >= t0 - 1e-9) & (z >= -c) & (z <= 0)
                    cand[:, 0] = np.where(ok & (t < cand[:, 0]), t, cand[:, 0])
            a = dr[:, 0] ** 2 + dr[:, 1] ** 2
            b = 2 * (oc[:, 0] * dr[:, 0] + oc[:, 1] * dr[:, 1])
            cq = oc[:, 0] ** 2 + oc[:, 1] ** 2 - r**2
            t_wall = (-b + np.sqrt(b * b - 4 * a * cq)) / (2 * a)  # leaving the cylinder
            z_wall = oc[:, 2] + t_wall * dr[:, 2]
            cand[:, 1] = np.where((t_wall > t0) & (z_wall >= -T) & (z_wall < -c), t_wall, np.inf)
            t_bottom = (-T - oc[:, 2]) / dr[:, 2]
        bottom = oc + t_bottom[:, None] * dr
        b_angle = np.arctan2(bottom[:, 1], bottom[:, 0])
        b_rho = np.hypot(bottom[:, 0], bottom[:, 1])
        on_burr = b_rho >= r - bump_heights(self.burrs, k, b_angle)
        cand[:, 2] = np.where(on_burr & (t_bottom > t0), t_bottom, np.inf)
        which = np.argmin(cand, axis=1)
        t_best = cand[np.arange(len(rays)), which]
        found = np.isfinite(t_best)
        q = oc + t_best[:, None] * dr  # hit points in the hole frame
        angle = np.arctan2(q[:, 1], q[:, 0])
        origin_shift = np.column_stack([self.centres[k], np.zeros(len(k))])
        for surface in range(3):
            sel = found & (which == surface)
            if not sel.any():
                continue
            qs, rs = q[sel], r[sel]
            if surface == 0:
                normal = _chamfer_normal(angle[sel])
                lit, sky = None, 0.75
            elif surface == 1:
                normal = np.column_stack(
                    [-np.cos(angle[sel]), -np.sin(angle[sel]), np.zeros(sel.sum())]
                )
                depth = -qs[:, 2]
                lit = self._bore_lit(qs + origin_shift[sel], qs)
                sky = 0.5 * (1 - depth / np.hypot(depth, 2 * rs))
            else:
                normal = np.tile([0.0, 0.0, 1.0], (sel.sum(), 1))
                lit = self._burr_lit(qs + origin_shift[sel], qs, rs)
                sky = 0.5 * rs**2 / (rs**2 + T**2)
            idx = rays[sel]
            self._shade(value, idx, qs + origin_shift[sel], normal, self.bore, eye, sky, lit)
            t_hit[idx] = t_best[sel]

    def _lights_local(self, points: np.ndarray) -> np.ndarray:
        """Unit directions (L, N, 3) in the plate frame from plate points (N, 3) to each light."""
        world = points @ self.R_world_obj.T + self.t_world_obj
        to_light, _ = self.lighting.towards_lights(world)
        return to_light @ self.R_world_obj

    def _bore_lit(self, points: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(L, N): which lights points on the bore (plate frame; q in the hole's frame) see:
        the ray to the light must reach the chamfer's foot before it leaves the cylinder."""
        ray = self._lights_local(points)
        lxy = ray[..., :2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s_exit = -2 * np.einsum("lni,ni->ln", lxy, q[:, :2]) / np.sum(lxy**2, axis=-1)
            s_top = (-self.chamfer_mm - q[None, :, 2]) / ray[..., 2]
        return (ray[..., 2] > 0) & (s_top <= s_exit)

    def _burr_lit(self, points: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(L, N): which lights points at the bottom rim see through the hole."""
        ray = self._lights_local(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (-self.chamfer_mm - q[None, :, 2]) / ray[..., 2]
        xy = q[None, :, :2] + s[..., None] * ray[..., :2]
        return (ray[..., 2] > 0) & (np.hypot(xy[..., 0], xy[..., 1]) < r[None])

    def _shade(
        self,
        value: np.ndarray,
        rays: np.ndarray,
        points: np.ndarray,
        normals: np.ndarray,
        material: Metal,
        eye: np.ndarray,
        sky: np.ndarray | float,
        lit: np.ndarray | None = None,
    ) -> None:
        """Write into ``value`` the radiance towards ``eye`` (world) of the hits ``points``
        (plate frame, unit ``normals``) of ``rays``."""
        world = points @ self.R_world_obj.T + self.t_world_obj
        to_eye = eye - world
        to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
        n_world = normals @ self.R_world_obj.T
        value[rays, 0] = material.radiance(world, n_world, to_eye, self.lighting, lit, sky)


def _chamfer_normal(angle: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) of a 45 degree chamfer at rim angles (N,): up and into the hole."""
    return np.column_stack([-np.cos(angle), -np.sin(angle), np.ones(len(angle))]) / np.sqrt(2)
