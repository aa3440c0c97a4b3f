"""Paper 002's method, the baseline: rectify the pair, SGBM disparities, the ring's contour
pixels back-projected with them, a RANSAC plane through those points, and the ray through
the inner contour's centroid met with the plane.

As the paper leaves its settings out: SGBM (OpenCV's, 5 paths) with blocks of 5 px and the
penalties OpenCV's documentation suggests, searched over ``disparities`` px centred on the
disparity of the two rectified frames' ring centres, on the ring's box only; RANSAC's
inlier distance half a pixel of disparity at the ring's range (2 mm at least).

Its stated uncertainty, which the paper does not give, is made to hold: the plane fit's
covariance times the correlation of the residuals along the contour (SGBM's blocks and
path penalties make neighbouring disparities share their errors), and, for the centre, the
distance between the centroid's ray and the centre of the inner contour back-projected onto
the plane as a bound of the perspective offset the method ignores (rectangular: u = d /
sqrt 3), and the subpixel disparities' locking towards whole pixels on a thin contour, a
bias of up to DISPARITY_LOCK_PX as a depth error along the ray (rectangular).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from measurement.consistency import correlation_factor
from measurement.errors import DegenerateFit, MeasurementError
from measurement.fitting import PlaneFit, fit_circle, fit_plane_ransac
from measurement.flange.circle3d import tangent_basis
from measurement.flange.segment import Ellipse, HsvRange, eight_bit, find_ring
from measurement.geometry import PosedCamera

BLOCK_PX = 5
DISPARITY_LOCK_PX = 0.2  # SGBM's parabola-fit subpixel disparities lock up to 0.1-0.2 px
MIN_INLIERS = 0.5


@dataclass(frozen=True, eq=False)
class PaperPose:
    """centre (3,) and unit normal (3,) (facing the rig) in the rig frame; covariance (5, 5)
    of (centre, a normal step along ``tangent`` (2, 3)); the plane fitted; points (M, 3):
    the contour points with a disparity, rig frame; inlier_fraction."""

    centre: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    covariance: np.ndarray
    inlier_fraction: float


def _rectified(
    frames: tuple[np.ndarray, np.ndarray], cameras: tuple[PosedCamera, PosedCamera]
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """Both frames rectified (Bouguet, every pixel kept: alpha 1), the left's rectifying
    rotation R1, its new projection P1 and the disparity-to-depth matrix Q."""
    (c1, _, _), (c2, R, t) = cameras
    size = (c1.width, c1.height)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        c1.camera_matrix, c1.dist_coeffs, c2.camera_matrix, c2.dist_coeffs, size, R,
        t.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY, alpha=1,
    )  # fmt: skip
    out = []
    for frame, cam, Rr, Pr in ((frames[0], c1, R1, P1), (frames[1], c2, R2, P2)):
        m1, m2 = cv2.initUndistortRectifyMap(
            cam.camera_matrix, cam.dist_coeffs, Rr, Pr, size, cv2.CV_16SC2
        )
        out.append(cv2.remap(frame, m1, m2, cv2.INTER_LINEAR))
    return out, R1, P1, Q


def _disparities(
    left: np.ndarray, right: np.ndarray, box: tuple[int, int, int, int], d0: float, count: int
) -> np.ndarray:
    """SGBM disparities (px, NaN where none) on the box (x0, y0, x1, y1) of the rectified
    left frame, searched over ``count`` px centred on d0."""
    grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in (left, right)]
    x0, y0, x1, y1 = box
    shift = int(np.floor(d0 - count / 2))
    pad = count + 2 * BLOCK_PX  # the matcher leaves its first count columns without disparity
    W = left.shape[1]
    a = max(x0 - pad, 0)
    lc = grey[0][y0:y1, a:x1]
    rc = np.zeros_like(lc)
    src0, src1 = a - shift, x1 - shift
    s0, s1 = max(src0, 0), min(src1, W)
    if s1 > s0:
        rc[:, s0 - src0 : s1 - src0] = grey[1][y0:y1, s0:s1]
    sgbm = cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=count,
        blockSize=BLOCK_PX,
        P1=8 * BLOCK_PX**2,
        P2=32 * BLOCK_PX**2,
        uniquenessRatio=10,
        disp12MaxDiff=1,
        speckleWindowSize=100,
        speckleRange=2,
    )
    d = sgbm.compute(lc, rc).astype(np.float64) / 16.0
    d[d < 0] = np.nan
    out = np.full((y1 - y0, x1 - x0), np.nan)
    out[:, :] = d[:, x0 - a :] + shift
    return out


def paper_pose(
    frames: tuple[np.ndarray, np.ndarray],
    cameras: tuple[PosedCamera, PosedCamera],
    colours: HsvRange,
    disparities: int,
    rng: np.random.Generator,
) -> PaperPose:
    """The paper's pose of the ring in a BGR pair; MeasurementError where it finds none, or
    RANSAC keeps fewer than half the contour points."""
    if any(cam.model != "pinhole" for cam, _, _ in cameras):
        raise MeasurementError("the paper's method rectifies pinhole cameras only, not fisheye")
    eight = (eight_bit(frames[0]), eight_bit(frames[1]))  # SGBM matches 8-bit images only
    try:
        (left, right), R1, P1, Q = _rectified(eight, cameras)
    except cv2.error as exc:
        raise MeasurementError(f"the pair could not be rectified: {exc.err}") from exc
    blob_l, blob_r = find_ring(left, colours), find_ring(right, colours)
    d0 = float(blob_l.inner.centre[0] - blob_r.inner.centre[0])
    contours, _ = cv2.findContours(
        blob_l.mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE
    )
    pixels = np.vstack([c.reshape(-1, 2) for c in contours])
    x0, y0 = pixels.min(axis=0)
    x1, y1 = pixels.max(axis=0) + 1
    count = int(16 * np.ceil(disparities / 16))
    disparity = _disparities(left, right, (x0, y0, x1, y1), d0, count)
    d = disparity[pixels[:, 1] - y0, pixels[:, 0] - x0]
    has = np.isfinite(d)
    if has.sum() < 0.25 * len(d):
        raise MeasurementError(
            f"SGBM found disparities on {100 * has.mean():.0f} % of the ring's contour only"
        )
    uvd = np.column_stack([pixels[has], d[has]]).astype(np.float64)
    rect = cv2.perspectiveTransform(uvd[None], Q)[0]
    points = rect @ R1  # rectified left -> rig (left camera) frame: R1^T x
    f, baseline = P1[0, 0], 1.0 / abs(Q[3, 2])
    z = float(np.median(points[:, 2]))
    threshold = max(2.0, 0.5 * z * z / (f * baseline))
    try:
        plane, inliers = fit_plane_ransac(points, threshold, rng)
    except DegenerateFit as exc:
        raise MeasurementError(f"the paper's RANSAC plane: {exc}") from exc
    fraction = float(inliers.mean())
    if fraction < MIN_INLIERS:
        raise MeasurementError(
            f"the paper's RANSAC plane keeps {100 * fraction:.0f} % of the contour points "
            f"(under {100 * MIN_INLIERS:.0f} %): the disparities on the ring do not lie on "
            "one plane"
        )
    u, v = blob_l.inner.centre
    ray = R1.T @ np.array([(u - P1[0, 2]) / f, (v - P1[1, 2]) / P1[1, 1], 1.0])
    n = plane.normal
    denominator = float(n @ ray)
    if abs(denominator) < 1e-9:
        raise MeasurementError("the paper's centre ray runs along the fitted plane")
    centre = -plane.d / denominator * ray
    normal = -n if n @ centre > 0 else n
    offset = _perspective_offset(blob_l.inner, R1, P1, plane, centre)
    tangent = tangent_basis(normal)
    factor = correlation_factor(plane.residuals)
    cov = np.zeros((5, 5))
    along = ray / abs(denominator)  # the centre's move per unit offset of the plane
    cov[:3, :3] = factor * plane.covariance[2, 2] * np.outer(along, along)
    cov[:3, :3] += offset**2 / 3 * (np.eye(3) - np.outer(normal, normal))  # in the plane
    locked = z * z / (f * baseline) * DISPARITY_LOCK_PX  # depth bias, mm
    cov[:3, :3] += locked**2 / 3 * np.outer(ray / ray[2], ray / ray[2])
    cov[3:, 3:] = factor * float(np.mean(np.diag(plane.covariance)[:2])) * np.eye(2)
    return PaperPose(centre, normal, tangent, cov, fraction)


def _perspective_offset(
    inner: Ellipse, R1: np.ndarray, P1: np.ndarray, plane: PlaneFit, centre: np.ndarray
) -> float:
    """How far (mm) the centroid's ray meets the plane from the centre of the inner contour
    back-projected onto it: the perspective offset of an ellipse's centre from the image of
    the circle's, which the paper's centre carries."""
    pts, _ = inner.points(np.linspace(0, 2 * np.pi, 90, endpoint=False))
    rays = (
        np.column_stack(
            [
                (pts[:, 0] - P1[0, 2]) / P1[0, 0],
                (pts[:, 1] - P1[1, 2]) / P1[1, 1],
                np.ones(len(pts)),
            ]
        )
        @ R1
    )  # R1^T ray, rig frame
    on_plane = rays * (-plane.d / (rays @ plane.normal))[:, None]
    u, v = tangent_basis(plane.normal)
    flat = np.column_stack([on_plane @ u, on_plane @ v])
    try:
        circle = fit_circle(flat)
    except DegenerateFit:
        return 0.0
    here = np.array([centre @ u, centre @ v])
    return float(np.linalg.norm(circle.centre - here))
