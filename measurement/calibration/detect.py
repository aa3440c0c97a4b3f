"""Finding a calibration target in one image, with a reason when it cannot be used."""

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from measurement.calibration.corners import refine_chessboard_corners
from measurement.calibration.target import TargetSpec
from measurement.edges import CoarseEllipse, locate_rim
from measurement.errors import DegenerateFit, PatternNotFound
from measurement.images import to_grey

BORDER_PX = 4.0
MIN_CHARUCO_CORNERS = 6
# squares beyond the corners found alternate by at least this fraction of the board's own
# contrast where the pattern goes on (a plain margin: near 0)
CONTINUES_FRACTION = 0.6
# a chessboard's dark and light cells differ by at least this many grey levels, and by this
# many times their spread within each colour (uneven light, noise)
MIN_SQUARE_CONTRAST = 8.0
SQUARES_APART = 3.0


@dataclass(frozen=True, eq=False)
class Detection:
    """points: (N, 2) float64 pixels in the order of ``TargetSpec.object_points``;
    sharpness: a focus measure of the target region (larger is sharper)."""

    points: np.ndarray
    sharpness: float
    ids: np.ndarray | None = None  # ChArUco: which object point each image point is


class TargetRejected(PatternNotFound):
    """The target was not usable in this image; reason is one of not_found, partial,
    larger_pattern."""

    code = "target_rejected"

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _grey8(pixels: np.ndarray) -> np.ndarray:
    g = to_grey(pixels)
    if g.max() > 255:
        g = g * (255.0 / g.max())
    return np.clip(g, 0, 255).astype(np.uint8)


def _square_level(grey: np.ndarray, pts: np.ndarray, cols: int, first: int) -> float:
    """Mean grey at the centre of the square spanned by corners first, first+1 and the two
    below them (one row of ``cols`` corners further)."""
    quad = pts[[first, first + 1, first + cols, first + cols + 1]]
    x, y = quad.mean(axis=0)
    return float(cv2.getRectSubPix(grey, (3, 3), (float(x), float(y))).mean())


def _orient_chessboard(grey: np.ndarray, pts: np.ndarray, target: TargetSpec) -> np.ndarray:
    """Put the corners in the spec's order: the square spanned by the first 2 x 2 corners is
    dark. Detectors may report a board turned by 180 degrees; the colour of that square,
    compared with its neighbour along the row, tells which end the count started from."""
    if target.centrosymmetric:
        return pts
    cols = target.cols
    if _square_level(grey, pts, cols, 0) > _square_level(grey, pts, cols, 1):
        return pts[::-1].copy()
    return pts


def _check_squares(grey: np.ndarray, pts: np.ndarray, target: TargetSpec) -> None:
    """TargetRejected unless the chessboard corners found enclose squares of alternating
    colour and the squares end beyond them as a board's do.

    A detector can report a grid that is not the board: corners two squares apart (then the
    cells between them are not alternately dark and light), or a block of a larger board, or
    of a board with more corners than declared (then one square past the outermost squares,
    where a board has its plain margin, more squares alternate). Cells are placed from the
    corners next to them (their mean inside; extrapolated along the grid outside), which
    holds under lens distortion where one homography would not; a side whose cells leave the
    image is not judged, so a larger board cut off by the image's edge goes unnoticed."""
    cols, rows = target.cols, target.rows
    g = pts.reshape(rows, cols, 2)
    h, w = grey.shape

    def levels(px: np.ndarray) -> np.ndarray | None:
        px = px.reshape(-1, 2)
        if (px < 2).any() or (px[:, 0] > w - 3).any() or (px[:, 1] > h - 3).any():
            return None
        return np.array(
            [cv2.getRectSubPix(grey, (3, 3), (float(x), float(y))).mean() for x, y in px]
        )

    cells = levels((g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:]) / 4)
    assert cells is not None  # inside the corners found, which are inside the image
    dark = (np.add.outer(np.arange(rows - 1), np.arange(cols - 1)) % 2 == 0).ravel()
    contrast = abs(float(cells[dark].mean() - cells[~dark].mean()))
    spread = float(np.sqrt(0.5 * (cells[dark].var() + cells[~dark].var())))
    if contrast < MIN_SQUARE_CONTRAST or contrast < SQUARES_APART * spread:
        raise TargetRejected(
            "not_found",
            f"the {cols} x {rows} corners found do not enclose squares of alternating colour "
            "(a grid of every other corner, or not a chessboard): check the pattern size",
        )
    sides = {
        "top": g,
        "bottom": g[::-1],
        "left": g.transpose(1, 0, 2),
        "right": g[:, ::-1].transpose(1, 0, 2),
    }
    for side, grid in sides.items():
        outer, inner = grid[0], grid[1]
        # one square past the outermost squares, or a quarter nearer (still past a board's
        # edge) where the image ends before that
        for d in (1.5, 1.25):
            line = outer + d * (outer - inner)  # the grid's line d squares out, at each corner
            ends = [line[0] + 0.5 * (line[0] - line[1]), line[-1] + 0.5 * (line[-1] - line[-2])]
            values = levels(np.vstack([ends[0], (line[:-1] + line[1:]) / 2, ends[1]]))
            if values is not None:
                break
        if values is None:
            continue
        if abs(float(values[0::2].mean() - values[1::2].mean())) > CONTINUES_FRACTION * contrast:
            raise TargetRejected(
                "larger_pattern",
                f"the squares go on beyond the {cols} x {rows} corners found (at the "
                f"pattern's {side}): the board has more corners than declared (check cols "
                "and rows: inner corners, not squares), or a larger board is partly in view",
            )


def _refine_corners(grey: np.ndarray, pts: np.ndarray, target: TargetSpec) -> np.ndarray:
    """Gradient-based corner refinement on a 23 x 23 px window (about one square for squares
    under 20 px, by the median corner spacing). On rendered boards it roughly halves the
    sector detector's corner error, also for 26-35 px squares, and larger windows did better
    than smaller ones; 23 x 23 is what OpenCV's sample calibrations use."""
    grid = pts.reshape(target.rows, target.cols, 2)
    spacing = float(
        np.median(
            np.concatenate(
                [
                    np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel(),
                    np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
                ]
            )
        )
    )
    half = int(np.clip(0.55 * spacing, 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    refined = cv2.cornerSubPix(
        grey, pts.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1), criteria
    )
    return refined.reshape(-1, 2).astype(np.float64)


def _refine_dot(grey: np.ndarray, centre: np.ndarray, half: int) -> np.ndarray | None:
    """The centre of one dot's image from subpixel rim points (logistic edge fits along rays)
    and a direct ellipse fit; None where the dot is too small or not cleanly separated."""
    x0, y0 = round(float(centre[0])) - half, round(float(centre[1])) - half
    if x0 < 0 or y0 < 0 or x0 + 2 * half >= grey.shape[1] or y0 + 2 * half >= grey.shape[0]:
        return None
    roi = grey[y0 : y0 + 2 * half + 1, x0 : x0 + 2 * half + 1]
    _, mask = cv2.threshold(roi, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    local = (float(centre[0] - x0), float(centre[1] - y0))
    inside = [c for c in contours if len(c) >= 12 and cv2.pointPolygonTest(c, local, False) > 0]
    if not inside:
        return None
    (cx, cy), (d1, d2), angle = cv2.fitEllipse(min(inside, key=cv2.contourArea))
    coarse = CoarseEllipse(np.array([cx, cy]), d1 / 2, d2 / 2, np.deg2rad(angle))
    if min(coarse.a, coarse.b) < 6:
        return None
    try:
        rim, valid = locate_rim(roi.astype(np.float64), coarse, 6)
    except DegenerateFit:
        return None
    if valid.sum() < 0.7 * len(valid):
        return None
    (ex, ey), _, _ = cv2.fitEllipseDirect(rim[valid].astype(np.float32))
    return np.array([ex + x0, ey + y0])


def _refine_dots(grey: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Blob centroids -> centres of the dots' image ellipses (see _refine_dot); dots that
    cannot be refined keep the blob detector's centre."""
    spacing = float(np.median(cKDTree(pts).query(pts, k=2)[0][:, 1]))
    half = int(0.5 * spacing)
    out = pts.copy()
    for k, p in enumerate(pts):
        refined = _refine_dot(grey, p, half)
        if refined is not None:
            out[k] = refined
    return out


def sharpness(grey: np.ndarray, pts: np.ndarray) -> float:
    """Variance of the Laplacian inside the target's bounding box."""
    x0, y0 = np.floor(pts.min(axis=0)).astype(int)
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int)
    roi = grey[max(y0, 0) : y1 + 1, max(x0, 0) : x1 + 1]
    return float(cv2.Laplacian(roi, cv2.CV_64F).var())


def _detect_charuco(grey: np.ndarray, target: TargetSpec) -> Detection:
    """ChArUco corners by marker id: partial views are fine, corners near the border are
    dropped. ids (N,) index TargetSpec.object_points()."""
    corners, ids, _, _ = cv2.aruco.CharucoDetector(target.charuco_board()).detectBoard(grey)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        found = 0 if ids is None else len(ids)
        raise TargetRejected(
            "not_found",
            f"only {found} ChArUco corners found (at least "
            f"{MIN_CHARUCO_CORNERS} needed): check the board, its dictionary "
            "(5x5, 100 markers) and the focus",
        )
    pts = corners.reshape(-1, 2).astype(np.float64)
    ids = ids.ravel()
    h, w = grey.shape
    keep = (
        (pts[:, 0] >= BORDER_PX)
        & (pts[:, 1] >= BORDER_PX)
        & (pts[:, 0] <= w - 1 - BORDER_PX)
        & (pts[:, 1] <= h - 1 - BORDER_PX)
    )
    if keep.sum() < MIN_CHARUCO_CORNERS:
        raise TargetRejected("partial", "too few ChArUco corners away from the image border")
    pts, ids = pts[keep], ids[keep]
    return Detection(pts, sharpness(grey, pts), ids)


def detect_target(pixels: np.ndarray, target: TargetSpec) -> Detection:
    """Detect the target: chessboards with OpenCV's corner finders, refined by cornerSubPix
    and then as intersections of subpixel edge lines (measurement.calibration.corners);
    circle grids with OpenCV's blob-based grid finder. Raises TargetRejected."""
    grey = _grey8(pixels)
    if target.kind == "charuco":
        return _detect_charuco(grey, target)
    if target.kind == "chessboard":
        # The classic finder first (fast, and what OpenCV's reference calibrations use), the
        # sector-based one for the boards it misses (blur, strong tilt, uneven light).
        ok, corners = cv2.findChessboardCorners(grey, target.pattern_size)
        if not ok:
            flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
            ok, corners = cv2.findChessboardCornersSB(grey, target.pattern_size, flags=flags)
    else:
        flags = (
            cv2.CALIB_CB_ASYMMETRIC_GRID
            if target.kind == "asymmetric_circles"
            else cv2.CALIB_CB_SYMMETRIC_GRID
        )
        ok, corners = cv2.findCirclesGrid(grey, target.pattern_size, flags=flags)
        if not ok:  # dark dots on white are the default; try the inverse print
            ok, corners = cv2.findCirclesGrid(255 - grey, target.pattern_size, flags=flags)
    if not ok or corners is None:
        raise TargetRejected(
            "not_found",
            f"no {target.kind} of {target.cols} x {target.rows} found (check the pattern size "
            "and that the whole target is in view)",
        )
    pts = corners.reshape(-1, 2).astype(np.float64)
    h, w = grey.shape
    if (
        pts.min() < BORDER_PX
        or (pts[:, 0] > w - 1 - BORDER_PX).any()
        or (pts[:, 1] > h - 1 - BORDER_PX).any()
    ):
        raise TargetRejected("partial", "the target touches the image border")
    if target.kind == "chessboard":
        _check_squares(grey, pts, target)
        pts = _orient_chessboard(grey, _refine_corners(grey, pts, target), target)
        grid = refine_chessboard_corners(grey, pts.reshape(target.rows, target.cols, 2))
        pts = grid.reshape(-1, 2)
    else:
        pts = _refine_dots(grey, pts)
    return Detection(pts, sharpness(grey, pts))
