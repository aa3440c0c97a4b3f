"""A robot's path against its own log: the frame alignment (robot base to rig), each stop's
position and orientation error, and ISO 9283 pose accuracy (AP) and repeatability (RP).

The base frame is solved from the path itself (least squares over every stop's position and
orientation, each weighted by its stated uncertainty), as a tracker's user registers a robot
when its base was not measured: the alignment then absorbs any error common to all stops
(a constant offset, a turn), so AP here is what remains after the best registration, not
the robot's absolute accuracy in a surveyed base frame. Stops whose logged pose is the same
(within SAME_POSE_MM, SAME_POSE_DEG) are visits of one commanded pose: AP_p is the distance
from their barycentre to it, RP_l = mean(l) + 3 S_l of their distances l from the
barycentre; AP_a, AP_b, AP_c and RP_a, RP_b, RP_c likewise for the turns about the base's
x, y, z axes (ISO 9283, 7.2 and 7.3).
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from measurement.errors import DegenerateFit

SAME_POSE_MM, SAME_POSE_DEG = 0.5, 0.05
MIN_STOPS = 3
ORIENTATION_FLOOR_DEG = 0.1


@dataclass(frozen=True, eq=False)
class Stop:
    """One measured stop: the TCP in the rig frame (R_rig_tcp, p_rig_tcp mm) with the
    position's covariance (3, 3) and the orientation's (3, 3, rad^2, a small rotation's
    vector), and the robot's log at that time (R_base_tcp, p_base_tcp)."""

    number: int
    time_s: float
    R_rig_tcp: np.ndarray
    p_rig_tcp: np.ndarray
    position_covariance: np.ndarray
    rotation_covariance: np.ndarray
    R_base_tcp: np.ndarray
    p_base_tcp: np.ndarray


@dataclass(frozen=True, eq=False)
class StopError:
    """In the base frame: position error (3,) mm measured less logged, its covariance, the
    orientation error's rotation vector (3,) deg (about base x, y, z) and its angle deg."""

    position: np.ndarray
    position_covariance: np.ndarray
    rotation_deg: np.ndarray
    angle_deg: float
    angle_u_deg: float


@dataclass(frozen=True, eq=False)
class PoseStatistics:
    """ISO 9283 figures of one commanded pose visited ``visits`` times (stop numbers)."""

    visits: tuple[int, ...]
    ap_p: float
    ap_p_u: float
    rp_l: float | None
    ap_abc: np.ndarray
    rp_abc: np.ndarray | None


@dataclass(frozen=True, eq=False)
class PathResult:
    R_rig_base: np.ndarray
    t_rig_base: np.ndarray
    alignment_rms_mm: float
    errors: tuple[StopError, ...]
    poses: tuple[PoseStatistics, ...]


def _rotvec(R: np.ndarray) -> np.ndarray:
    return np.asarray(Rotation.from_matrix(R).as_rotvec())


def _align(stops: Sequence[Stop]) -> tuple[np.ndarray, np.ndarray]:
    """R_rig_base, t_rig_base that best map the logged poses onto the measured ones."""
    start = Rotation.from_matrix(np.array([s.R_rig_tcp @ s.R_base_tcp.T for s in stops])).mean()
    sp = np.array([np.sqrt(np.trace(s.position_covariance) / 3) for s in stops])
    sr = np.array([np.sqrt(np.trace(s.rotation_covariance) / 3) for s in stops])
    # the orientations' weight has a floor: a tool rotation defined a little off (the
    # artefact's CMM frame against the robot's tool frame) turns every stop alike, and must
    # not turn the positions' fit with it where the positions fix the base's rotation
    sp, sr = np.maximum(sp, 1e-4), np.maximum(sr, np.deg2rad(ORIENTATION_FLOOR_DEG))
    R0 = start.as_matrix()
    t0 = np.mean([s.p_rig_tcp - R0 @ s.p_base_tcp for s in stops], axis=0)

    def residuals(x: np.ndarray) -> np.ndarray:
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        out = []
        for s, a, b in zip(stops, sp, sr, strict=True):
            out.append((s.p_rig_tcp - (R @ s.p_base_tcp + x[3:])) / a)
            out.append(_rotvec(s.R_rig_tcp @ (R @ s.R_base_tcp).T) / b)
        return np.concatenate(out)

    fit = least_squares(residuals, np.r_[start.as_rotvec(), t0], method="lm")
    return Rotation.from_rotvec(fit.x[:3]).as_matrix(), fit.x[3:]


def _groups(stops: Sequence[Stop]) -> list[list[int]]:
    """Indices of the stops by commanded pose (the same logged pose)."""
    groups: list[list[int]] = []
    for i, s in enumerate(stops):
        for g in groups:
            first = stops[g[0]]
            near = np.linalg.norm(s.p_base_tcp - first.p_base_tcp) <= SAME_POSE_MM
            turn = np.rad2deg(np.linalg.norm(_rotvec(s.R_base_tcp @ first.R_base_tcp.T)))
            if near and turn <= SAME_POSE_DEG:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def _statistics(stops: Sequence[Stop], errors: Sequence[StopError], g: list[int]) -> PoseStatistics:
    attained = np.array([stops[i].p_base_tcp + errors[i].position for i in g])
    commanded = np.mean([stops[i].p_base_tcp for i in g], axis=0)
    bary = attained.mean(axis=0)
    gap = bary - commanded
    ap_p = float(np.linalg.norm(gap))
    e = gap / ap_p if ap_p > 0 else np.array([1.0, 0.0, 0.0])
    cov = sum(errors[i].position_covariance for i in g) / len(g) ** 2
    abc = np.array([errors[i].rotation_deg for i in g])
    rp_l = rp_abc = None
    if len(g) > 1:
        dist = np.linalg.norm(attained - bary, axis=1)
        rp_l = float(dist.mean() + 3 * dist.std(ddof=1))
        rp_abc = 3 * abc.std(axis=0, ddof=1)
    return PoseStatistics(
        tuple(stops[i].number for i in g),
        ap_p,
        float(np.sqrt(e @ cov @ e)),
        rp_l,
        abc.mean(axis=0),
        rp_abc,
    )


def path_errors(stops: Sequence[Stop]) -> PathResult:
    """The alignment, each stop's error and each commanded pose's ISO 9283 figures."""
    if len(stops) < MIN_STOPS:
        raise DegenerateFit(
            f"{len(stops)} stops measured: the robot's base frame needs {MIN_STOPS} or more"
        )
    R, t = _align(stops)
    errors = []
    for s in stops:
        dp = R.T @ (s.p_rig_tcp - t) - s.p_base_tcp
        rv = _rotvec(R.T @ s.R_rig_tcp @ s.R_base_tcp.T)
        angle = float(np.linalg.norm(rv))
        axis = rv / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
        rc = R.T @ s.rotation_covariance @ R
        errors.append(
            StopError(
                dp,
                R.T @ s.position_covariance @ R,
                np.rad2deg(rv),
                float(np.rad2deg(angle)),
                float(np.rad2deg(np.sqrt(axis @ rc @ axis))),
            )
        )
    rms = float(np.sqrt(np.mean([np.sum(e.position**2) for e in errors])))
    poses = tuple(_statistics(stops, errors, g) for g in _groups(stops))
    return PathResult(R, t, rms, tuple(errors), poses)
