"""Ray casting with pixel-area integration: the radiance each pixel of a camera collects.

Every pixel is first sampled at its centre; pixels whose neighbourhood changes value (an edge
runs through it) are integrated by ``supersample`` x ``supersample`` samples spread evenly
over the pixel's area [x - 0.5, x + 0.5] x [y - 0.5, y + 0.5] (see :func:`area_samples`).
Pixel (x, y) has its centre at (x, y): the convention of the whole library.

Viewing rays come from the exact inverse of the lens model, evaluated on a coarse grid and
interpolated with bicubic splines to pixel centres, then linearly (the local Jacobian)
within a pixel for the area samples (together below 1e-4 px for smooth distortion, tested):
a 12 MP frame stays affordable.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.interpolate import RectBivariateSpline

from measurement.camera import CameraIntrinsics, undistort_points
from measurement.synthetic.cameras import RigCamera

GRID_STEP = 16
# Radiance step between neighbouring pixel centres that marks an edge; smooth shading changes
# far less per pixel and is sampled at pixel centres.
EDGE_STEP = 0.01
ROWS_PER_TILE = 256


class Surface(Protocol):
    channels: int

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays from one ``origin`` (3,) along unit ``dirs`` (N, 3), world mm -> distance t
        (N,) (inf for a miss) and radiance (N, channels) at the hit."""
        ...


@dataclass(frozen=True)
class Scene:
    surfaces: Sequence[Surface]
    background: tuple[float, ...] = (0.0,)

    @property
    def channels(self) -> int:
        return len(self.background)

    def trace(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit per ray from ``origin`` (3,): distance (N,) and radiance (N, C)."""
        n = len(dirs)
        t_best = np.full(n, np.inf)
        value = np.tile(np.asarray(self.background, dtype=np.float64), (n, 1))
        for surface in self.surfaces:
            t, v = surface.intersect(origin, dirs)
            closer = t < t_best
            t_best[closer] = t[closer]
            value[closer] = v[closer]
        return t_best, value


class RayGrid:
    """Camera-frame unit viewing directions for any pixel position of one camera."""

    def __init__(self, camera: CameraIntrinsics, step: int = GRID_STEP) -> None:
        xs = np.arange(-2 * step, camera.width + 2 * step, step, dtype=np.float64)
        ys = np.arange(-2 * step, camera.height + 2 * step, step, dtype=np.float64)
        gx, gy = np.meshgrid(xs, ys)
        xy = undistort_points(np.column_stack([gx.ravel(), gy.ravel()]), camera)
        self._u = RectBivariateSpline(ys, xs, xy[:, 0].reshape(gy.shape), kx=3, ky=3)
        self._v = RectBivariateSpline(ys, xs, xy[:, 1].reshape(gy.shape), kx=3, ky=3)

    def normalised_grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Pixel grid (len(ys), len(xs)) -> normalised coordinates (len(ys), len(xs), 2)."""
        return np.stack([self._u(ys, xs), self._v(ys, xs)], axis=-1)


def area_samples(n: int) -> np.ndarray:
    """(n*n, 2) sample offsets (dx, dy) spread over a pixel [-0.5, 0.5]^2: a sheared grid
    ("n-rooks") whose n*n x values and n*n y values are all distinct and evenly spaced, so an
    edge aligned with the pixel grid is resolved to 1/n^2 px, not 1/n as on a square grid."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    dx = (i + (j + 0.5) / n) / n - 0.5
    dy = (j + (i + 0.5) / n) / n - 0.5
    return np.column_stack([dx.ravel(), dy.ravel()])


def _directions(xy: np.ndarray) -> np.ndarray:
    d = np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _edge_pixels(value: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Pixels whose 8-neighbourhood changes surface or steps in value (an edge).

    An edge (with a curvature radius well above a pixel) that crosses a pixel's area leaves
    at least one of the 8 neighbouring centres on its other side, so these are all the pixels
    that need area sampling.
    """
    diff = np.zeros(hit.shape, dtype=bool)
    v = value.reshape(*hit.shape, -1)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, hit.shape[0] - dy), slice(max(dx, 0), hit.shape[1] + min(dx, 0)))
        b = (slice(dy, None), slice(max(-dx, 0), hit.shape[1] + min(-dx, 0)))
        change = (np.abs(v[a] - v[b]).max(axis=-1) > EDGE_STEP) | (hit[a] != hit[b])
        diff[a] |= change
        diff[b] |= change
    return diff


@dataclass(frozen=True)
class Radiance:
    """Area-integrated radiance (H, W, C) and the depth Z (H, W) at pixel centres (inf where
    no surface), in the camera frame, mm."""

    image: np.ndarray
    depth: np.ndarray


def render_radiance(
    scene: Scene, camera: RigCamera, supersample: int = 8, adaptive: bool = True
) -> Radiance:
    """Integrate the scene's radiance over each pixel of ``camera``.

    adaptive: supersample only pixels an edge passes through (exact for piecewise-constant
    scenes); otherwise supersample every pixel (textured scenes).
    """
    intr = camera.intrinsics
    rays = RayGrid(intr)
    origin = camera.t_world_cam
    out = np.empty((intr.height, intr.width, scene.channels))
    depth = np.empty((intr.height, intr.width))
    n = supersample
    offsets = area_samples(n)
    xs_pad = np.arange(-1, intr.width + 1, dtype=np.float64)
    for y0 in range(0, intr.height, ROWS_PER_TILE):
        ys = np.arange(y0, min(y0 + ROWS_PER_TILE, intr.height), dtype=np.float64)
        # normalised coordinates at pixel centres, with a one-pixel frame for interpolation
        grid = rays.normalised_grid(xs_pad, np.arange(ys[0] - 1, ys[-1] + 2))
        d_cam = _directions(grid[1:-1, 1:-1]).reshape(-1, 3)
        d_world = d_cam @ camera.R_world_cam.T
        t, value = scene.trace(origin, d_world)
        depth[y0 : y0 + len(ys)] = (t * d_cam[:, 2]).reshape(len(ys), -1)
        hit_shape = (len(ys), intr.width)
        if adaptive:
            hit = np.where(np.isfinite(t), 1, 0).reshape(hit_shape)
            refine = np.flatnonzero(_edge_pixels(value, hit))
        else:
            refine = np.arange(t.size)
        if n > 1 and refine.size:
            r, c = refine // intr.width + 1, refine % intr.width + 1
            jx = (grid[r, c + 1] - grid[r, c - 1]) / 2  # (M, 2) per pixel step in x
            jy = (grid[r + 1, c] - grid[r - 1, c]) / 2
            xy = (
                grid[r, c][:, None, :]
                + offsets[None, :, 0, None] * jx[:, None, :]
                + offsets[None, :, 1, None] * jy[:, None, :]
            )
            d = _directions(xy.reshape(-1, 2)) @ camera.R_world_cam.T
            _, v = scene.trace(origin, d)
            value[refine] = v.reshape(refine.size, n * n, -1).mean(axis=1)
        out[y0 : y0 + len(ys)] = value.reshape(len(ys), intr.width, -1)
    return Radiance(out, depth)
