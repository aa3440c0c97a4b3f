"""The artefact's 6-DoF pose from its identified sphere centres, the TCP through the tool
offset, and what both inherit from the centres' joint covariance.

The pose is the weighted Kabsch fit of the artefact's reference centres onto the measured
ones. Everything reported (the TCP's position and fixed-axis angles, the sphere-to-sphere
lengths) is a function of the measured centres alone, so its covariance is J S J^T with S
the centres' joint covariance (3S, 3S): the image noise per sphere (block diagonal), the
reference's own uncertainty, and the calibration's share (dense: one calibration error moves
every sphere). J is taken by central differences of the whole fit.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from measurement.consistency import Consistency
from measurement.geometry import rigid_transform


@dataclass(frozen=True, eq=False)
class ToolOffset:
    """The TCP in the artefact frame: x_art = R_art_tcp @ x_tcp + t_art_tcp (mm)."""

    R_art_tcp: np.ndarray
    t_art_tcp: np.ndarray

    @classmethod
    def of(cls, offset_mm: tuple[float, ...], rotation_deg: tuple[float, ...]) -> "ToolOffset":
        R = Rotation.from_euler("xyz", rotation_deg, degrees=True).as_matrix()
        return cls(R, np.asarray(offset_mm, dtype=np.float64))


def euler_xyz_deg(R: np.ndarray) -> np.ndarray:
    """Fixed-axis x, y, z angles (3,) deg of a rotation: R = Rz @ Ry @ Rx."""
    return np.asarray(Rotation.from_matrix(R).as_euler("xyz", degrees=True))


@dataclass(frozen=True, eq=False)
class ArtefactPose:
    """x_rig = R_rig_art @ x_art + t_rig_art; the TCP's values (6,): x, y, z mm, rx, ry, rz
    deg (R_rig_tcp as euler_xyz_deg) with their covariance (6, 6), and the calibration's
    share of it; the orientation's covariance as a small rotation's vector (3, 3) rad^2;
    residuals (S, 3) mm measured less fitted centres; lengths: (S*(S-1)/2,)
    measured less reference distances, covariance (L, L), pairs (L, 2) sphere indices."""

    R_rig_art: np.ndarray
    t_rig_art: np.ndarray
    tcp: np.ndarray
    tcp_covariance: np.ndarray
    tcp_calibration: np.ndarray | None
    rotation_covariance: np.ndarray
    residuals: np.ndarray
    length_errors: np.ndarray
    length_covariance: np.ndarray
    pairs: np.ndarray
    consistency: Consistency

    @property
    def R_rig_tcp(self) -> np.ndarray:
        return np.asarray(Rotation.from_euler("xyz", self.tcp[3:], degrees=True).as_matrix())


def _fit(
    reference: np.ndarray, measured: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    t = rigid_transform(reference, measured, weights)
    return t.R_target_source, t.t_target_source


def _outputs(
    reference: np.ndarray,
    weights: np.ndarray,
    tool: ToolOffset,
    pairs: np.ndarray,
    R_tcp0: np.ndarray,
) -> Callable[[np.ndarray], np.ndarray]:
    """measured centres (S, 3) -> [TCP position (3), angles (3), its turn from R_tcp0 as a
    small rotation's vector (3, rad), lengths (L)]."""
    ref_lengths = np.linalg.norm(reference[pairs[:, 0]] - reference[pairs[:, 1]], axis=1)

    def f(measured: np.ndarray) -> np.ndarray:
        R, t = _fit(reference, measured, weights)
        R_tcp = R @ tool.R_art_tcp
        turn = Rotation.from_matrix(R_tcp @ R_tcp0.T).as_rotvec()
        tcp = np.r_[R @ tool.t_art_tcp + t, euler_xyz_deg(R_tcp), turn]
        lengths = np.linalg.norm(measured[pairs[:, 0]] - measured[pairs[:, 1]], axis=1)
        return np.r_[tcp, lengths - ref_lengths]

    return f


def _jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, step: float) -> np.ndarray:
    base = f(x)
    J = np.zeros((len(base), x.size))
    for j in range(x.size):
        d = np.zeros(x.size)
        d[j] = step
        hi, lo = f(x + d.reshape(x.shape)), f(x - d.reshape(x.shape))
        diff = hi - lo
        diff[3:6] = (diff[3:6] + 180.0) % 360.0 - 180.0  # angles across +-180
        J[:, j] = diff / (2 * step)
    return J


def artefact_pose(
    reference: np.ndarray,
    measured: np.ndarray,
    noise: np.ndarray,
    calibration: np.ndarray | None,
    reference_u_mm: float,
    tool: ToolOffset,
    limb_u_mm: float = 0.0,
) -> ArtefactPose:
    """The pose of the artefact whose reference centres (S, 3) were measured at (S, 3),
    with the image noise's covariances (S, 3, 3) and the calibration's share of the
    centres' joint covariance (3S, 3S) or None.

    The fit's residuals are checked against what the stated covariances predict (image
    noise and the reference's u: the calibration moves the artefact as a whole and hardly
    bends it); where the chi-square test rejects them, the noise is grown by the Birge
    ratio before it is propagated. limb_u_mm: the standard uncertainty of a shift that
    moves every centre alike (the edges' offset towards the light, measurement.spheres.
    measure): it moves the TCP, not the lengths.
    """
    S = len(reference)
    cov_each = noise + reference_u_mm**2 * np.eye(3)
    weights = 1.0 / np.trace(cov_each, axis1=1, axis2=2)
    R, t = _fit(reference, measured, weights)
    residuals = measured - (reference @ R.T + t)
    chi2 = float(sum(r @ np.linalg.solve(c, r) for r, c in zip(residuals, cov_each, strict=True)))
    check = Consistency("the measured centres' departures from the artefact", chi2, 3 * S - 6)
    stated = np.zeros((3 * S, 3 * S))
    for k in range(S):
        stated[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = cov_each[k] * check.factor**2
    pairs = np.array([(i, j) for i in range(S) for j in range(i + 1, S)])
    f = _outputs(reference, weights, tool, pairs, R @ tool.R_art_tcp)
    J = _jacobian(f, measured, 0.01)
    cal_share = None if calibration is None else J @ calibration @ J.T
    common = limb_u_mm**2 * np.kron(np.ones((S, S)), np.eye(3))
    total = J @ (stated + common + (0 if calibration is None else calibration)) @ J.T
    values = f(measured)
    return ArtefactPose(
        R_rig_art=R,
        t_rig_art=t,
        tcp=values[:6],
        tcp_covariance=total[:6, :6],
        tcp_calibration=None if cal_share is None else cal_share[:6, :6],
        rotation_covariance=total[6:9, 6:9],
        residuals=residuals,
        length_errors=values[9:],
        length_covariance=total[9:, 9:],
        pairs=pairs,
        consistency=check,
    )
