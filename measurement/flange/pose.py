"""A flange pose as either method gives it, and the features it yields with their
uncertainties (first-order propagation of the pose's covariance)."""

from dataclasses import dataclass, replace

import numpy as np

from measurement.flange.circle3d import Ring3D
from measurement.flange.paper import PaperPose


@dataclass(frozen=True, eq=False)
class FlangePose:
    """centre (3,) mm and unit normal (3,) facing the rig, rig frame; covariance (5, 5) of
    (centre, a normal step along ``tangent`` (2, 3), rad); radii (inner, outer) mm with
    their (2, 2) covariance, None where the method measures none; ``method`` names it.
    calibration (5, 5) and radii_calibration (2, 2): the calibration's share of the two
    covariances (included in them), None where unknown."""

    method: str
    centre: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    covariance: np.ndarray
    radii: np.ndarray | None = None
    radii_covariance: np.ndarray | None = None
    calibration: np.ndarray | None = None
    radii_calibration: np.ndarray | None = None

    @classmethod
    def of_ring(cls, ring: Ring3D) -> "FlangePose":
        cal = ring.calibration_covariance
        return cls(
            "circle_3d",
            ring.centre,
            ring.normal,
            ring.tangent,
            ring.covariance[:5, :5],
            ring.radii,
            ring.covariance[5:, 5:],
            None if cal is None else cal[:5, :5],
            None if cal is None else cal[5:, 5:],
        )

    @classmethod
    def of_paper(cls, paper: PaperPose, ring: Ring3D | None) -> "FlangePose":
        """The paper's pose; the calibration's share taken from the 3D circle of the same
        pair where it was fitted (both methods triangulate the same ring through the same
        calibration: its error moves them alike, to first order)."""
        pose = cls("paper", paper.centre, paper.normal, paper.tangent, paper.covariance)
        if ring is None or ring.calibration_covariance is None:
            return pose
        share = FlangePose.of_ring(ring).in_tangent(pose.tangent).calibration
        assert share is not None
        return replace(pose, covariance=pose.covariance + share, calibration=share)

    def in_tangent(self, tangent: np.ndarray) -> "FlangePose":
        """The same pose with its normal's covariance stated along another tangent basis."""
        T = np.eye(5)
        T[3:, 3:] = tangent @ self.tangent.T

        def moved(c: np.ndarray | None) -> np.ndarray | None:
            return None if c is None else T @ c @ T.T

        return replace(
            self,
            tangent=tangent,
            covariance=T @ self.covariance @ T.T,
            calibration=moved(self.calibration),
        )

    def calibration_share(self) -> "FlangePose | None":
        """The pose with the calibration's share as its covariance (None where unknown)."""
        if self.calibration is None:
            return None
        return replace(self, covariance=self.calibration, radii_covariance=self.radii_calibration)

    def without_calibration(self) -> "FlangePose":
        """The pose with the measurement's own share only (what averaging over frames can
        reduce: a calibration error is the same in every frame)."""
        if self.calibration is None:
            return self
        radii = self.radii_covariance
        if radii is not None and self.radii_calibration is not None:
            radii = radii - self.radii_calibration
        return replace(self, covariance=self.covariance - self.calibration, radii_covariance=radii)

    def normal_at(self, step: np.ndarray) -> np.ndarray:
        n = self.normal + step @ self.tangent
        return n / np.linalg.norm(n)


def normal_angles(n: np.ndarray) -> tuple[float, float, float]:
    """(tilt from the camera's axis, turn about X, turn about Y), degrees, of a normal n
    facing the camera (n_z < 0): n = R_y(angle_y) R_x(angle_x) (0, 0, -1)."""
    tilt = np.degrees(np.arccos(np.clip(-n[2], -1.0, 1.0)))
    angle_x = np.degrees(np.arcsin(np.clip(n[1], -1.0, 1.0)))
    angle_y = np.degrees(np.arctan2(-n[0], -n[2]))
    return float(tilt), float(angle_x), float(angle_y)


def normal_of_angles(angle_x_deg: float, angle_y_deg: float) -> np.ndarray:
    """The unit normal (3,) facing the camera whose normal_angles are (angle_x, angle_y)."""
    ax, ay = np.radians([angle_x_deg, angle_y_deg])
    return np.array([-np.sin(ay) * np.cos(ax), np.sin(ax), -np.cos(ay) * np.cos(ax)])


def pose_values(pose: FlangePose) -> dict[str, tuple[float, float]]:
    """Each pose feature's (value, standard uncertainty) by name (recipe.POSE_FEATURES)."""
    c, C = pose.centre, pose.covariance
    out = {f"centre_{a}": (float(c[k]), float(np.sqrt(C[k, k]))) for k, a in enumerate("xyz")}
    g = c / np.linalg.norm(c)
    out["range"] = (float(np.linalg.norm(c)), float(np.sqrt(g @ C[:3, :3] @ g)))
    angles = np.array(normal_angles(pose.normal))
    h = 1e-6
    J = np.column_stack(
        [
            (
                np.array(normal_angles(pose.normal_at(h * e)))
                - np.array(normal_angles(pose.normal_at(-h * e)))
            )
            / (2 * h)
            for e in np.eye(2)
        ]
    )
    u = np.sqrt(np.einsum("ij,jk,ik->i", J, C[3:, 3:], J))
    # near frontal the tilt is |a step|: its spread is the normal's own, not its slope's
    spread = float(np.degrees(np.sqrt(np.trace(C[3:, 3:]) / 2)))
    u[0] = max(u[0], spread) if angles[0] < 3 * spread else u[0]
    for name, value, sd in zip(
        ("normal_tilt", "normal_angle_x", "normal_angle_y"), angles, u, strict=True
    ):
        out[name] = (float(value), float(sd))
    if pose.radii is not None and pose.radii_covariance is not None:
        sd_r = np.sqrt(np.diag(pose.radii_covariance))
        out["inner_diameter"] = (2 * float(pose.radii[0]), 2 * float(sd_r[0]))
        out["diameter"] = (2 * float(pose.radii[1]), 2 * float(sd_r[1]))
    return out


def disagreement(a: FlangePose, b: FlangePose) -> dict[str, tuple[float, float]]:
    """How far two methods' poses lie apart: centres (mm) and normals (deg), each with the
    standard uncertainty of the difference (the two poses' independent)."""
    d = a.centre - b.centre
    distance = float(np.linalg.norm(d))
    C = a.covariance[:3, :3] + b.covariance[:3, :3]
    u_c = float(np.sqrt(d @ C @ d) / distance) if distance > 0 else float(np.sqrt(np.trace(C) / 3))
    angle = float(np.degrees(np.arccos(np.clip(a.normal @ b.normal, -1.0, 1.0))))
    u_n = float(
        np.degrees(np.sqrt((np.trace(a.covariance[3:, 3:]) + np.trace(b.covariance[3:, 3:])) / 2))
    )
    return {
        "methods.centre_disagreement": (distance, u_c),
        "methods.normal_disagreement": (angle, u_n),
    }
