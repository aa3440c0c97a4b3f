"""Guided capture: what the views uploaded so far cover of the image, which tilts they show,
and where the next view should go, from the target's points as detected (before any
calibration).

Each view's tilt comes from a rough camera: the focal length that the views' homographies
imply with the principal point at the image centre (OpenCV's initCameraMatrix2D, or a
normal lens's width-sized focal length for a single view) and a pose by PnP without
distortion; a few degrees off is good enough to say "tilt more". The next view goes to the
third of the image whose grid cells are least covered (corners before edges before the
middle: distortion is largest there), tilted towards the direction fewest views lean in.
The same rules as the quality report: coverage counted on its grid (GOOD_COVERAGE), a view
counts as tilted beyond TILTED_DEG, GOOD_VIEWS views, and two views facing each of four
directions before calling it enough.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from measurement.calibration.quality import (
    GOOD_COVERAGE,
    GOOD_VIEWS,
    REGIONS,
    TILTED_DEG,
    coverage_grid,
)

AIM_TILT_DEG = 40.0  # a calibration view tilted this far pins the focal length best
# where a region's shortage matters most: corners, then edges, then the middle
REGION_ORDER = (0, 2, 6, 8, 1, 3, 5, 7, 4)
DIRECTIONS = ("left", "right", "up", "down")  # which way the board's face turns
ENOUGH_PER_DIRECTION = 2


@dataclass(frozen=True, eq=False)
class CaptureGuide:
    """views: those with the target found; coverage (fraction of grid cells with a point)
    and the grid of counts; tilts_deg and leans (one of DIRECTIONS, or None below
    TILTED_DEG) per view; the next view: its region's name and box (x0, y0, x1, y1) in
    fractions of the image, the tilt and direction to aim for; done: the views are enough
    by the quality report's rules; advice: the next view in a sentence."""

    views: int
    coverage: float
    coverage_grid: np.ndarray
    tilts_deg: tuple[float, ...]
    leans: tuple[str | None, ...]
    next_region: str
    next_box: tuple[float, float, float, float]
    next_lean: str
    done: bool
    advice: str


def _rough_poses(
    points: Sequence[np.ndarray], object_points: Sequence[np.ndarray], size: tuple[int, int]
) -> list[np.ndarray]:
    """Per view, the board's rotation in a rough camera (see the module's text)."""
    obj = [np.asarray(o, dtype=np.float32) for o in object_points]
    img = [np.asarray(p, dtype=np.float32) for p in points]
    K = np.array([[size[0], 0, size[0] / 2], [0, size[0], size[1] / 2], [0, 0, 1.0]])
    if len(points) >= 2:
        try:
            guess = cv2.initCameraMatrix2D(obj, img, size)
            if np.all(np.isfinite(guess)) and guess[0, 0] > 0:
                K = guess
        except cv2.error:
            pass
    rotations = []
    for o, p in zip(obj, img, strict=True):
        ok, rvec, _ = cv2.solvePnP(o, p, K, None)
        rotations.append(cv2.Rodrigues(rvec)[0] if ok else np.eye(3))
    return rotations


def _lean(R: np.ndarray) -> tuple[float, str | None]:
    """The tilt (deg) and which way the board's face looks in the image (its normal towards
    the camera, along the image's x to the right and y down)."""
    m = -R[:, 2] * np.sign(R[2, 2] or 1.0)  # the normal, towards the camera
    tilt = float(np.degrees(np.arccos(min(abs(m[2]), 1.0))))
    if tilt <= TILTED_DEG:
        return tilt, None
    if abs(m[0]) >= abs(m[1]):
        return tilt, "right" if m[0] > 0 else "left"
    return tilt, "down" if m[1] > 0 else "up"


def capture_guide(
    points: Sequence[np.ndarray], object_points: Sequence[np.ndarray], size: tuple[int, int]
) -> CaptureGuide:
    """points: per view with the target found, its image points (N, 2) px; object_points:
    the target points they are (N, 3) mm; size: (width, height)."""
    grid = coverage_grid(list(points), size)
    cover = float((grid > 0).mean())
    tilts, leans = [], []
    for R in _rough_poses(points, object_points, size) if points else []:
        t, lean = _lean(R)
        tilts.append(t)
        leans.append(lean)
    rows, cols = grid.shape
    fill = []
    for k in range(len(REGIONS)):
        r, c = divmod(k, 3)
        cell = grid[r * rows // 3 : (r + 1) * rows // 3, c * cols // 3 : (c + 1) * cols // 3]
        fill.append(float((cell > 0).mean()))
    region = min(REGION_ORDER, key=lambda k: fill[k])
    r, c = divmod(region, 3)
    box = (c / 3, r / 3, (c + 1) / 3, (r + 1) / 3)
    counts = {d: leans.count(d) for d in DIRECTIONS}
    lean = min(DIRECTIONS, key=lambda d: counts[d])
    done = (
        len(tilts) >= GOOD_VIEWS
        and cover >= GOOD_COVERAGE
        and min(counts.values()) >= ENOUGH_PER_DIRECTION
    )
    if done:
        advice = (
            f"{len(tilts)} views cover {cover:.0%} of the image, tilted every way: enough to "
            "calibrate (more views still lower the uncertainty)"
        )
    else:
        advice = (
            f"next: the board in the {REGIONS[region]} of the image (that third is "
            f"{fill[region]:.0%} covered), its face turned {lean} by about "
            f"{AIM_TILT_DEG:.0f} degrees ({counts[lean]} views lean that way); "
            f"{len(tilts)} views so far, {GOOD_VIEWS} or more wanted"
        )
    return CaptureGuide(
        len(tilts),
        cover,
        grid,
        tuple(tilts),
        tuple(leans),
        REGIONS[region],
        box,
        lean,
        done,
        advice,
    )
