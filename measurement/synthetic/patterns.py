"""Radiance patterns on a plane (coordinates in mm -> radiance), for targets and parts."""

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from measurement.synthetic.surfaces import Pattern


def chessboard(
    cols: int, rows: int, pitch: float, dark: float = 0.1, light: float = 0.9
) -> Pattern:
    """A board of (cols + 1) x (rows + 1) squares of ``pitch`` mm, inner corners at
    (j * pitch, i * pitch) for j < cols, i < rows (OpenCV's patternSize = (cols, rows)); the
    square [0, pitch]^2 is dark; light outside the squares (the board's margin)."""

    def f(xy: np.ndarray) -> np.ndarray:
        ix, iy = np.floor(xy[:, 0] / pitch), np.floor(xy[:, 1] / pitch)
        inside = (ix >= -1) & (ix <= cols - 1) & (iy >= -1) & (iy <= rows - 1)
        dark_square = inside & ((ix + iy) % 2 == 0)
        return np.where(dark_square, dark, light)[:, None]

    return f


@dataclass(frozen=True, eq=False)
class Dots:
    """Disks on a background; each disk's rim may carry burrs (radius bumps over an angle).

    centres (M, 2) mm; radii (M,) mm; burrs: (disk index, angle rad, angular width rad,
    radial height mm) tuples, outward positive.
    """

    centres: np.ndarray
    radii: np.ndarray
    dot: float
    background: float
    burrs: tuple[tuple[int, float, float, float], ...] = ()

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.centres)

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        reach = float(self.radii.max()) + max((b[3] for b in self.burrs), default=0.0)
        out = np.full((len(xy), 1), self.background)
        # points farther than any disk reaches end their search early (most of a plate)
        dist, k = self._tree.query(xy, k=1, distance_upper_bound=reach * 1.0001)
        near = np.isfinite(dist)
        xy, k = xy[near], k[near]
        rel = xy - self.centres[k]
        r = np.hypot(rel[:, 0], rel[:, 1])
        limit = self.radii[k].astype(np.float64).copy()
        if self.burrs:
            angle = np.arctan2(rel[:, 1], rel[:, 0])
            for idx, a0, width, height in self.burrs:
                da = np.angle(np.exp(1j * (angle - a0)))
                bump = height * np.clip(1 - np.abs(da) / (width / 2), 0, None)
                limit = np.where(k == idx, limit + bump, limit)
        out[near, 0] = np.where(r <= limit, self.dot, self.background)
        return out


def blobs(
    centres: np.ndarray, sigmas: np.ndarray, amplitudes: np.ndarray, base: Pattern
) -> Pattern:
    """Gaussian blobs added to a base pattern: specular highlights (+) or stains (-)."""

    def f(xy: np.ndarray) -> np.ndarray:
        v = base(xy).astype(np.float64).copy()
        for c, s, a in zip(centres, sigmas, amplitudes, strict=True):
            near = np.flatnonzero(
                (np.abs(xy[:, 0] - c[0]) < 5 * s) & (np.abs(xy[:, 1] - c[1]) < 5 * s)
            )
            d2 = ((xy[near] - c) ** 2).sum(axis=1)
            v[near] += (a * np.exp(-d2 / (2 * s * s)))[:, None]
        return np.clip(v, 0.0, 1.0)

    return f


def noise_texture(
    rng: np.random.Generator,
    scale_mm: float,
    mean: float = 0.5,
    contrast: float = 0.35,
    channels: int = 1,
    octaves: int = 12,
) -> Callable[[np.ndarray], np.ndarray]:
    """Band-limited random texture: a sum of plane waves with random directions and phases,
    wavelengths from ``scale_mm`` to 8 x ``scale_mm`` (good texture for stereo matching)."""
    angles = rng.uniform(0, np.pi, octaves)
    wavelengths = scale_mm * 2 ** rng.uniform(0, 3, octaves)
    phases = rng.uniform(0, 2 * np.pi, octaves)
    k = np.column_stack([np.cos(angles), np.sin(angles)]) * (2 * np.pi / wavelengths)[:, None]
    tint = rng.uniform(0.7, 1.0, channels)

    def f(xy: np.ndarray) -> np.ndarray:
        s = np.sin(xy @ k.T + phases).sum(axis=1) / np.sqrt(octaves / 2)
        v = np.clip(mean + contrast * s / 2.5, 0.02, 0.98)
        return v[:, None] * tint[None, :]

    return f


def bitmap(image: np.ndarray, px_per_mm: float, dark: float = 0.1, light: float = 0.9) -> Pattern:
    """A printed grey bitmap (H, W) uint8 with its top-left corner at the plane origin;
    nearest-pixel lookup (print at a fine resolution); light outside the print."""
    levels = dark + (light - dark) * (image.astype(np.float64) / 255.0)
    h, w = image.shape

    def f(xy: np.ndarray) -> np.ndarray:
        u = np.floor(xy[:, 0] * px_per_mm).astype(np.intp)
        v = np.floor(xy[:, 1] * px_per_mm).astype(np.intp)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        out = np.full(len(xy), light)
        out[inside] = levels[v[inside], u[inside]]
        return out[:, None]

    return f
