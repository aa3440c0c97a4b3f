"""Chessboard corners as intersections of subpixel edge lines.

cornerSubPix finds the point where image gradients are orthogonal to the offsets from it. On a
blurred, pixel-integrated saddle that point carries a systematic error of a few hundredths of
a pixel that follows the board's geometry (it scales the board's image slightly, which a PnP
turns into a distance error). Here each of the two edges crossing at a corner is located by
logistic edge fits on both sides of the corner (where the edge is clean), a line is fitted
through them, and the corner is the lines' intersection: edge positions are unbiased and at
the noise bound, and the two sides' residual curvature from lens distortion cancels.
"""

import numpy as np

from measurement.edges import refine_edge_points
from measurement.errors import DegenerateFit

NEAR, FAR = 0.18, 0.42  # edge samples between these fractions of the square, on each side
SAMPLES_PER_SIDE = 12


def _edge_line(
    grey: np.ndarray, corner: np.ndarray, along: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """(point, unit direction) of the edge leaving ``corner`` along ``along`` (both ways)."""
    normal = np.array([-along[1], along[0]])
    half = int(np.clip(0.3 * spacing, 3, 8))
    pts = []
    for side in (1.0, -1.0):  # the edge's polarity flips at the corner: fit each side alone
        t = side * spacing * np.linspace(NEAR, FAR, SAMPLES_PER_SIDE)
        origins = corner + t[:, None] * along
        found = refine_edge_points(grey, origins, np.tile(normal, (len(t), 1)), half)
        if found.valid.sum() < SAMPLES_PER_SIDE // 2:
            return None
        pts.append(found.points[found.valid])
    p = np.vstack(pts)
    centre = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centre)
    return centre, vt[0]


def _intersect(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    (p, d), (q, e) = a, b
    A = np.column_stack([d, -e])
    if abs(np.linalg.det(A)) < 1e-6:
        raise DegenerateFit("corner edges are parallel")
    s, _ = np.linalg.solve(A, q - p)
    return p + s * d


def refine_chessboard_corners(grey: np.ndarray, grid_px: np.ndarray) -> np.ndarray:
    """Corners (rows, cols, 2) px -> the same, each the intersection of its two edge lines.

    The edge directions come from the neighbouring corners of the grid; a corner whose edges
    cannot be fitted (too close to the border, occluded) keeps its input position.
    """
    g = np.asarray(grey, dtype=np.float64)
    rows, cols, _ = grid_px.shape
    out = grid_px.astype(np.float64).copy()
    for i in range(rows):
        for j in range(cols):
            c = grid_px[i, j]
            u = grid_px[i, min(j + 1, cols - 1)] - grid_px[i, max(j - 1, 0)]
            v = grid_px[min(i + 1, rows - 1), j] - grid_px[max(i - 1, 0), j]
            su = np.linalg.norm(u) / (min(j + 1, cols - 1) - max(j - 1, 0))
            sv = np.linalg.norm(v) / (min(i + 1, rows - 1) - max(i - 1, 0))
            lu = _edge_line(g, c, u / np.linalg.norm(u), su)
            lv = _edge_line(g, c, v / np.linalg.norm(v), sv)
            if lu is None or lv is None:
                continue
            try:
                out[i, j] = _intersect(lu, lv)
            except DegenerateFit:
                continue
    return out
