"""A sphere's outline in one calibrated view as the cone of rays that graze it.

The rays from the camera centre that touch a sphere form a right circular cone whose axis
passes through the sphere's centre: every grazing ray makes the same angle alpha with the
axis. Their unit vectors therefore lie on one plane, n . r = cos(alpha), n the axis, so the
axis is the normal of the plane fitted to the undistorted rim rays (exact for any lens
distortion the calibration models, at any angle off the optical axis). The ellipse centre
the naive method triangulates is not the image of the sphere's centre: off the axis the two
part by up to a pixel for these spheres, a millimetre or more in space.

The axis' covariance follows from the plane fit's residual scatter, grown by the residuals'
correlation along the outline (measurement.consistency.correlation_factor).
"""

from dataclasses import dataclass

import numpy as np

from measurement.camera import CameraIntrinsics, project_points, undistort_points
from measurement.consistency import correlation_factor
from measurement.errors import DegenerateFit

OUTLIER_SIGMAS = 5.0  # the paper's 5 sigma rule, on the robust scatter of the fit's residuals
MIN_POINTS = 24
MAX_SPREAD_PX = 0.5  # a sphere's outline fits its cone to hundredths of a pixel


@dataclass(frozen=True, eq=False)
class Cone:
    """axis (3,) unit, in the camera frame, towards the sphere's centre; half_angle (rad);
    axis_covariance (3, 3) rad^2 (rank 2: across the axis), and the rim points (N, 2) px
    it was fitted to."""

    axis: np.ndarray
    half_angle: float
    axis_covariance: np.ndarray
    points: np.ndarray

    def centre_image(self, camera: CameraIntrinsics) -> np.ndarray:
        """The sphere centre's image (2,) px: the axis projected."""
        return project_points(self.axis[None], camera)[0]

    def centre_image_covariance(self, camera: CameraIntrinsics) -> np.ndarray:
        """(2, 2) px^2 of centre_image, by differences along the two directions across the
        axis (one standard deviation each)."""
        w, v = np.linalg.eigh(self.axis_covariance)
        J = np.zeros((2, 2))
        for k in (1, 2):  # the two non-zero eigenvalues
            step = np.sqrt(max(w[k], 0.0)) * v[:, k]
            plus = project_points((self.axis + step)[None], camera)[0]
            minus = project_points((self.axis - step)[None], camera)[0]
            J[:, k - 1] = (plus - minus) / 2
        return J @ J.T


def rays(points_px: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Unit rays (N, 3) in the camera frame of pixels (N, 2)."""
    xy = undistort_points(points_px, camera)
    r = np.column_stack([xy, np.ones(len(xy))])
    return r / np.linalg.norm(r, axis=1, keepdims=True)


def _plane(r: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """The plane n . r = c through unit vectors r (N, 3): n (towards the vectors), c, and
    the scatter matrix's eigenvalues (ascending) and eigenvectors."""
    mean = r.mean(axis=0)
    d = r - mean
    w, v = np.linalg.eigh(d.T @ d)
    n = v[:, 0] * np.sign(v[:, 0] @ mean)
    return n, float(n @ mean), w, v


def fit_cone(points_px: np.ndarray, camera: CameraIntrinsics, reject: bool = True) -> Cone:
    """The grazing cone of a sphere from its rim points (N, 2) px in ``camera``; points
    beyond OUTLIER_SIGMAS of the robust residual scatter are dropped (twice) unless not
    ``reject`` (points kept before: a refit with a perturbed camera keeps the same)."""
    if len(points_px) < MIN_POINTS:
        raise DegenerateFit(f"{len(points_px)} rim points: a sphere's outline needs {MIN_POINTS}")
    r_all = rays(points_px, camera)
    keep = np.ones(len(r_all), bool)
    for _ in range(2 if reject else 0):
        n, c, w, v = _plane(r_all[keep])
        res = r_all @ n - c
        scale = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
        keep = np.abs(res) <= OUTLIER_SIGMAS * max(scale, 1e-12)
        if keep.sum() < MIN_POINTS:
            raise DegenerateFit("the outline is not round: too few rim points fit one cone")
    n, c, w, v = _plane(r_all[keep])
    if not 0 < c < 1:
        raise DegenerateFit("the rim rays do not form a cone around a sphere")
    res = r_all[keep] @ n - c
    # the residual across the cone, in pixels at the camera's focal length
    spread_px = float(np.sqrt(np.mean(res**2))) / np.sqrt(1 - c * c) * camera.camera_matrix[0, 0]
    if spread_px > MAX_SPREAD_PX:
        raise DegenerateFit(
            f"the outline departs {spread_px:.1f} px RMS from a sphere's: two spheres "
            "overlapping in this view, or a sphere partly hidden"
        )
    factor = correlation_factor(res)  # in the rays' order around the outline
    s2 = float(res @ res) / max(len(res) - 3, 1) * factor
    # the normal's covariance: s^2 over the scatter's two larger eigenvalues, across n
    cov = s2 * (
        np.outer(v[:, 1], v[:, 1]) / (w[1] - w[0]) + np.outer(v[:, 2], v[:, 2]) / (w[2] - w[0])
    )
    return Cone(
        axis=n,
        half_angle=float(np.arccos(c)),
        axis_covariance=cov,
        points=np.asarray(points_px)[keep],
    )
