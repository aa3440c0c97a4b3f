"""Each measuring region's subpixel edge and its line or circle fit.

Stack the frames -> Gaussian pre-filter -> pixel contours (Otsu) -> normals from the Kroon
kernel, zero-phase filtered along each contour -> the contour pixels inside each region ->
logistic subpixel edges on the stacked, unfiltered image -> back-projection to Z = part height
-> line / circle fits with outlier rejection.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose, image_to_plane
from measurement.edges import LOGISTIC_TO_GAUSS_SIGMA, refine_edge_points
from measurement.errors import PatternNotFound
from measurement.fitting import fit_circle
from measurement.gauging import Circle, Edge, Line, fit_edge, oriented, with_position_floor
from measurement.images import to_grey
from measurement.orientation import contour_normals
from measurement.pipelines.base import InputImage, check_image_size
from measurement.planar.recipe import AnnulusRegion, PlanarGaugeParams, RectangleRegion, Region

# Type B: a straight edge's position still errs by this much once noise is gone (the pixel
# grid's phase against the edge model; `python -m bench planar` measures it on rendered edges).
EDGE_SYSTEMATIC_PX = 0.004
MIN_EDGE_POINTS = 10
MIN_CONTOUR_PX = 20  # shorter contours are specks of dust or noise
MIN_CONTRAST = 8.0  # Otsu's classes of a backlight alone lie about 3 noise sigmas apart


@dataclass(frozen=True, eq=False)
class RegionEdge:
    """A region's subpixel edge points (N, 2) px and on the plane at part height (N, 2) mm,
    the inliers of its fit (N,), and the fit: its covariance with the stated Type B per edge
    (edge), and without it (random)."""

    points_px: np.ndarray
    points_mm: np.ndarray
    inliers: np.ndarray
    edge: Edge
    random: Edge


def stack_frames(images: Sequence[InputImage], camera: CameraIntrinsics) -> np.ndarray:
    """The mean (H, W) float64 of the frames (noise falls as 1/sqrt(N); no alignment: the
    part and camera are still)."""
    total = np.zeros((camera.height, camera.width))
    for image in images:
        grey = to_grey(image.pixels()).astype(np.float64)
        check_image_size(image, grey, camera)
        total += grey
    return total / len(images)


def contour_pixels(filtered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel contours of the Otsu-thresholded image and their normals: (N, 2) px, (N, 2)."""
    g8 = cv2.normalize(filtered, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    _, mask = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    _check_a_part_shows(filtered, mask > 0)
    # every boundary (outer and hole), since the part sits inside the backlight's frame
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    pts, normals = [], []
    for c in contours:
        if len(c) < MIN_CONTOUR_PX:
            continue
        c = c.reshape(-1, 2)
        pts.append(c)
        normals.append(contour_normals(filtered, c, closed=True))
    if not pts:
        raise PatternNotFound("no edges found: is the backlight on and the part in view?")
    return np.vstack(pts).astype(np.float64), np.vstack(normals)


def _check_a_part_shows(filtered: np.ndarray, light_mask: np.ndarray) -> None:
    """PatternNotFound where the image holds no part: Otsu's two classes (part and backlight)
    lie closer than MIN_CONTRAST times their own spread, as a backlight alone splits its noise."""
    dark, light = filtered[~light_mask], filtered[light_mask]
    if dark.size == 0 or light.size == 0:
        raise PatternNotFound("no part found in the image: it is uniform (is the camera live?)")
    spread = np.sqrt(0.5 * (dark.var() + light.var()))
    contrast = float(light.mean() - dark.mean())
    if contrast < MIN_CONTRAST * spread:
        raise PatternNotFound(
            f"no part found in the image: its dark and light differ by {contrast:.1f} grey "
            f"levels, {contrast / max(spread, 1e-12):.1f} times their noise (at least "
            f"{MIN_CONTRAST:.0f} needed): is the part in place and the backlight on?"
        )


def edge_contours(stacked: np.ndarray, params: PlanarGaugeParams) -> tuple[np.ndarray, np.ndarray]:
    """The pixel contours (N, 2) px of the pre-filtered stack and their normals (N, 2)."""
    filtered = (
        cv2.GaussianBlur(stacked, (0, 0), params.prefilter_sigma_px)
        if params.prefilter_sigma_px > 0
        else stacked
    )
    return contour_pixels(filtered)


def fit_region_edge(points_mm: np.ndarray, region: Region) -> tuple[Edge, np.ndarray]:
    """The region's line (directed along the rectangle's axis) or circle, and its inliers."""
    edge, inliers = fit_edge(points_mm, region.edge_shape)
    if isinstance(region, RectangleRegion) and isinstance(edge, Line):
        edge = oriented(edge, region.axis)
    return edge, inliers


def locate_edges(
    stacked: np.ndarray,
    params: PlanarGaugeParams,
    camera: CameraIntrinsics,
    plane: PlanePose,
    contours: tuple[np.ndarray, np.ndarray] | None = None,
    systematic: bool = True,
) -> dict[str, RegionEdge]:
    """Each region's subpixel edge and fit; PatternNotFound names a region without an edge.

    contours: the stack's pixel contours and normals where already found (edge_contours);
    systematic: add the stated Type B per edge (EDGE_SYSTEMATIC_PX) to the fit's covariance.
    """
    px, normals = contours if contours is not None else edge_contours(stacked, params)
    at_height = plane.raised(params.part_height_mm)
    on_plane = image_to_plane(px, camera, at_height)
    out = {}
    for region in params.regions:
        inside = region.contains(on_plane)
        if inside.sum() < MIN_EDGE_POINTS:
            raise PatternNotFound(
                f"region '{region.name}' holds {int(inside.sum())} edge pixels (at least "
                f"{MIN_EDGE_POINTS} needed): is the part in place, and the region on its edge?"
            )
        found = refine_edge_points(
            stacked, px[inside], normals[inside], params.profile_half_length_px
        )
        if found.valid.sum() < MIN_EDGE_POINTS:
            raise PatternNotFound(
                f"region '{region.name}': only {int(found.valid.sum())} of {int(inside.sum())} "
                "edge profiles show a clean edge: is the part's edge in the region (not "
                "another edge beside it), and in focus?"
            )
        pts = found.points[found.valid]
        if isinstance(region, AnnulusRegion):
            pts = _undo_blur_curvature(pts, found.width[found.valid])
        pts_mm = image_to_plane(pts, camera, at_height)
        edge, inliers = fit_region_edge(pts_mm, region)
        floored = with_position_floor(edge, EDGE_SYSTEMATIC_PX * _mm_per_px(camera, at_height))
        out[region.name] = RegionEdge(pts, pts_mm, inliers, floored if systematic else edge, edge)
    return out


def edge_curve(edge: Edge, region: Region) -> np.ndarray:
    """(K, 2) mm points of a fitted edge across its region, for drawing."""
    if isinstance(edge, Circle):
        t = np.linspace(0, 2 * np.pi, 361)
        return edge.centre + edge.radius * np.column_stack([np.cos(t), np.sin(t)])
    half = 0.5 * float(np.ptp(region.outline() @ edge.direction))
    s = np.linspace(-half, half, 2)
    return edge.point + s[:, None] * edge.direction


def _mm_per_px(camera: CameraIntrinsics, plane: PlanePose) -> float:
    """Millimetres on the plane per pixel near the image centre."""
    return float(abs(plane.camera_centre[2]) / camera.camera_matrix[0, 0])


def _undo_blur_curvature(points_px: np.ndarray, width_px: np.ndarray) -> np.ndarray:
    """Move points of a curved edge outwards by sigma^2 / (2 r): a blurred disk's half-level
    contour lies that far inside its true edge (r: radius of curvature in pixels)."""
    rough = fit_circle(points_px)
    centre, radius = rough.centre, rough.radius
    sigma = np.median(width_px) * LOGISTIC_TO_GAUSS_SIGMA
    d = points_px - centre
    return points_px + d / np.linalg.norm(d, axis=1, keepdims=True) * (sigma**2 / (2 * radius))
