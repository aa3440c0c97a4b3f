"""Stations of one part put together: hole identities from the nominal layout, the rigid
transform of each station onto the others through the holes they share (paper 000's SVD
alignment, Eqs. 1-5), and the part frame the recipe defines.

Frames: a station's holes are in its rig reference frame ("ref", the reference camera's, mm);
the stitched frame is the ref frame of the base station (the one with most holes); the part
frame is the nominal layout's (CAD). Transforms map source into target as in
measurement.geometry: x_target = R_target_source @ x_source + t_target_source.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from measurement.consistency import mahalanobis_chi2
from measurement.errors import DegenerateFit, InvalidInput, MeasurementError
from measurement.geometry import RigidTransform, icp, rigid_transform
from measurement.pose import skew

MIN_SHARED = 3


@dataclass(frozen=True, eq=False)
class Layout:
    """The nominal holes in the part frame: ids (N,), positions (N, 3) mm, diameters (N,) mm."""

    ids: tuple[str, ...]
    positions: np.ndarray
    diameters: np.ndarray

    def __post_init__(self) -> None:
        if len(set(self.ids)) != len(self.ids):
            raise InvalidInput("hole ids must be unique")
        if self.positions.shape != (len(self.ids), 3) or self.diameters.shape != (len(self.ids),):
            raise InvalidInput("a layout needs one position (x, y, z) and diameter per hole")

    def index(self, ids: Sequence[str]) -> np.ndarray:
        where = {h: k for k, h in enumerate(self.ids)}
        return np.array([where[h] for h in ids], dtype=np.intp)

    def min_spacing(self) -> float:
        d = np.linalg.norm(self.positions[:, None] - self.positions[None], axis=2)
        return float(np.min(d[np.triu_indices(len(d), 1)])) if len(d) > 1 else np.inf


def map_with_covariance(
    transform: RigidTransform,
    points: np.ndarray,
    covariances: np.ndarray,
    pose_covariance: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) and covariances (N, 3, 3) through a 3-D rigid transform whose (rotation,
    translation) covariance (6, 6) (as RigidTransform's) adds J C J^T, J = [-[R p]x, I]."""
    R = transform.R_target_source
    mapped = transform.apply(points)
    cov = R @ covariances @ R.T
    if pose_covariance is not None:
        J = np.concatenate(
            [-skew(points @ R.T), np.broadcast_to(np.eye(3), (len(points), 3, 3))], axis=2
        )
        cov = cov + J @ pose_covariance @ J.transpose(0, 2, 1)
    return mapped, cov


def pose_covariance(
    transform: RigidTransform, source: np.ndarray, pair_covariances: np.ndarray
) -> np.ndarray:
    """(6, 6) covariance of a fitted rigid transform's (rotation, translation), from the
    covariances (N, 3, 3) of its pairs' misfit (target and mapped source together): the
    inverse of sum J^T S^-1 J over the pairs (rather than RigidTransform's, from the residual
    scatter of a handful of pairs)."""
    m = source @ transform.R_target_source.T
    J = np.concatenate([-skew(m), np.broadcast_to(np.eye(3), (len(m), 3, 3))], axis=2)
    info = np.einsum("nai,nab,nbj->ij", J, np.linalg.inv(pair_covariances), J)
    return np.linalg.inv(info)


def identify(
    centres: np.ndarray, layout: Layout, R_ref_part: np.ndarray, t_ref_part: np.ndarray
) -> tuple[np.ndarray, RigidTransform]:
    """Which nominal hole each measured centre (M, 3) ref is, from a rough pose of the part
    in the rig frame (the station's prior): (M,) layout indices (-1 for none) and the
    part -> ref transform refined on the identified holes.

    Each round assigns measured to predicted holes one to one (least total distance) within
    a gate, starting at 0.4 of the smallest nominal spacing, and refits the pose to them.
    """
    pose = RigidTransform.from_pose(R_ref_part, t_ref_part)
    gate = 0.4 * layout.min_spacing()
    index = np.full(len(centres), -1, dtype=np.intp)
    for _ in range(3):
        predicted = pose.apply(layout.positions)
        d = np.linalg.norm(centres[:, None] - predicted[None], axis=2)
        rows, cols = linear_sum_assignment(np.where(d <= gate, d, 1e9))
        ok = d[rows, cols] <= gate
        index[:] = -1
        index[rows[ok]] = cols[ok]
        if ok.sum() < MIN_SHARED:
            break
        try:
            pose = rigid_transform(layout.positions[cols[ok]], centres[rows[ok]])
        except DegenerateFit:
            break
        gate = min(gate, max(0.1 * layout.min_spacing(), 10 * pose.residual_rms))
    return index, pose


@dataclass(frozen=True, eq=False)
class StationHoles:
    """One station's identified holes: ids (M,), in its ref frame centres (M, 3) mm with
    covariances (M, 3, 3), and diameters (M,) with standard deviations (M,) mm."""

    station: int
    ids: tuple[str, ...]
    centres: np.ndarray
    covariances: np.ndarray
    diameters: np.ndarray
    diameter_std: np.ndarray


@dataclass(frozen=True)
class StationFit:
    """How a station joined the others: its transform into the stitched frame (None if it
    could not), the hole ids it was fitted on, the RMS of their 3-D residuals (mm), and the
    reason it failed. The base station (base) defines the stitched frame: the identity, no
    shared holes, RMS 0. chi2 on dof: the residuals against the covariances of the pairs
    they join (3 per shared hole less the 6 of the transform)."""

    station: int
    transform: RigidTransform | None
    shared: tuple[str, ...]
    residual_rms_mm: float
    error: str | None = None
    base: bool = False
    chi2: float = 0.0
    dof: int = 0


@dataclass(frozen=True, eq=False)
class Stitched:
    """Holes of all stitched stations in the stitched frame: ids (K,), centres (K, 3) mm and
    covariances (K, 3, 3), each the inverse-covariance weighted mean over the stations that
    saw it (seen_in); diameters, diameter_std (K,) mm; per-station fits."""

    ids: tuple[str, ...]
    centres: np.ndarray
    covariances: np.ndarray
    diameters: np.ndarray
    diameter_std: np.ndarray
    seen_in: tuple[tuple[int, ...], ...]
    stations: tuple[StationFit, ...]

    def usable(self) -> list[int]:
        """Indices of the holes seen by a station that was stitched (holes only stations
        left out saw are out)."""
        keep = {s.station for s in self.stations if s.transform is not None}
        return [k for k, seen in enumerate(self.seen_in) if keep.intersection(seen)]


def _fit_station(
    station: StationHoles,
    known: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    icp_distance_mm: float | None,
) -> tuple[RigidTransform, np.ndarray, tuple[str, ...], float]:
    """Kabsch of a station's shared holes onto their stitched positions (optionally refined
    by ICP on all its holes against all stitched ones): transform, its pose covariance,
    shared ids, and the chi-square of the residuals against their pairs' covariances."""
    shared = tuple(h for h in station.ids if h in known)
    if len(shared) < MIN_SHARED:
        raise DegenerateFit(
            f"shares {len(shared)} hole(s) ({', '.join(shared) or 'none'}) with the stitched "
            f"stations; at least {MIN_SHARED} not in one line are needed: move the part less "
            "between stations"
        )
    mine = [station.ids.index(h) for h in shared]
    source = station.centres[mine]
    target = np.array([_fused(known[h])[0] for h in shared])
    target_cov = np.array([_fused(known[h])[1] for h in shared])
    weights = 1.0 / np.trace(station.covariances[mine] + target_cov, axis1=1, axis2=2)
    try:
        fit = rigid_transform(source, target, weights)
    except DegenerateFit as exc:
        raise DegenerateFit(f"its shared holes {', '.join(shared)}: {exc}") from exc
    if icp_distance_mm is not None:
        everything = np.array([_fused(v)[0] for v in known.values()])
        fit = icp(station.centres, everything, fit, max_distance=icp_distance_mm)
    R = fit.R_target_source
    pair_cov = target_cov + R @ station.covariances[mine] @ R.T
    residual = target - fit.apply(source)
    fit = RigidTransform(
        R, fit.t_target_source, 1.0, residual, np.ones(len(shared), bool), fit.covariance
    )
    return fit, pose_covariance(fit, source, pair_cov), shared, mahalanobis_chi2(residual, pair_cov)


def _fused(observations: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-covariance weighted mean (3,) of points with covariances, and its covariance."""
    info = sum(np.linalg.inv(c) for _, c in observations)
    cov = np.linalg.inv(info)
    return cov @ sum(np.linalg.inv(c) @ p for p, c in observations), cov


def stitch(stations: Sequence[StationHoles], icp_distance_mm: float | None = None) -> Stitched:
    """All stations in the frame of the base station (most holes; the lowest index on a tie).

    Stations join one at a time, the one sharing most holes with those already joined first,
    each by the weighted SVD rigid transform of its shared holes onto their stitched
    positions (optionally refined by ICP, pairing by proximity within icp_distance_mm instead
    of by id). A station sharing fewer than 3 holes, or only holes in a line, is left out
    with the reason; the others are kept. A hole's stitched covariance holds its own and
    its station transform's uncertainty.
    """
    if not stations:
        raise InvalidInput("no stations to stitch")
    base = max(stations, key=lambda s: (len(s.ids), -s.station))
    known: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    diameters: dict[str, list[tuple[float, float]]] = {}
    seen: dict[str, list[int]] = {}
    fits: dict[int, StationFit] = {}

    def add(station: StationHoles, points: np.ndarray, cov: np.ndarray) -> None:
        for k, h in enumerate(station.ids):
            known.setdefault(h, []).append((points[k], cov[k]))
            diameters.setdefault(h, []).append((station.diameters[k], station.diameter_std[k]))
            seen.setdefault(h, []).append(station.station)

    identity = RigidTransform.from_pose(np.eye(3), np.zeros(3))
    add(base, base.centres, base.covariances)
    fits[base.station] = StationFit(base.station, identity, (), 0.0, base=True)
    waiting = [s for s in stations if s is not base]
    while waiting:
        waiting.sort(key=lambda s: (-sum(h in known for h in s.ids), s.station))
        station = waiting.pop(0)
        try:
            fit, pose_cov, shared, chi2 = _fit_station(station, known, icp_distance_mm)
        except MeasurementError as exc:
            fits[station.station] = StationFit(station.station, None, (), np.nan, str(exc))
            continue
        add(station, *map_with_covariance(fit, station.centres, station.covariances, pose_cov))
        fits[station.station] = StationFit(
            station.station, fit, shared, fit.residual_rms, chi2=chi2, dof=3 * len(shared) - 6
        )
    ids = tuple(known)
    fused = [_fused(known[h]) for h in ids]
    diam = [_weighted_mean(diameters[h]) for h in ids]
    return Stitched(
        ids=ids,
        centres=np.array([f[0] for f in fused]),
        covariances=np.array([f[1] for f in fused]),
        diameters=np.array([d[0] for d in diam]),
        diameter_std=np.array([d[1] for d in diam]),
        seen_in=tuple(tuple(seen[h]) for h in ids),
        stations=tuple(fits[s.station] for s in sorted(stations, key=lambda s: s.station)),
    )


def _weighted_mean(values: list[tuple[float, float]]) -> tuple[float, float]:
    """Inverse-variance mean of (value, std) pairs with finite values, and its std."""
    v = np.array([x for x, _ in values])
    s = np.array([u for _, u in values])
    ok = np.isfinite(v) & np.isfinite(s) & (s > 0)
    if not ok.any():
        return float(np.nanmean(v)) if np.isfinite(v).any() else np.nan, np.nan
    w = 1.0 / s[ok] ** 2
    return float(w @ v[ok] / w.sum()), float(1.0 / np.sqrt(w.sum()))


Datum = Callable[[np.ndarray], RigidTransform]
"""datum(stitched centres (K, 3)) -> the stitched -> part transform."""


def best_fit_datum(layout: Layout, ids: Sequence[str]) -> Datum:
    """The part frame as the least-squares rigid fit of the measured holes ``ids`` onto
    their nominal positions (all holes weigh alike, as a CAD best fit does)."""
    nominal = layout.positions[layout.index(ids)]

    def datum(centres: np.ndarray) -> RigidTransform:
        return rigid_transform(centres, nominal)

    return datum


def hole_datum(layout: Layout, ids: Sequence[str], origin: str, direction: str) -> Datum:
    """The part frame of datum holes (3-2-1): Z normal to the least-squares plane of all
    measured centres (towards the nominal +Z), the ``origin`` hole at its nominal position
    on that plane, X turned so that ``origin`` -> ``direction`` runs as nominally."""
    where = {h: k for k, h in enumerate(ids)}
    for h in (origin, direction):
        if h not in where:
            raise DegenerateFit(f"datum hole {h} was not measured")
    o, d = where[origin], where[direction]
    nominal_o, nominal_d = layout.positions[layout.index([origin, direction])]
    heading = np.arctan2(*(nominal_d - nominal_o)[1::-1])
    Rz = np.array(
        [[np.cos(heading), -np.sin(heading), 0], [np.sin(heading), np.cos(heading), 0], [0, 0, 1]]
    )

    def datum(centres: np.ndarray) -> RigidTransform:
        q = centres - centres.mean(axis=0)
        normal = np.linalg.svd(q, full_matrices=False)[2][2]
        # the nominal +Z points out of the measured face, towards the cameras
        if normal @ -centres.mean(axis=0) < 0:
            normal = -normal
        run = centres[d] - centres[o]
        x = run - (run @ normal) * normal
        x /= np.linalg.norm(x)
        R_frame = np.column_stack([x, np.cross(normal, x), normal])  # datum axes in stitched
        R = Rz @ R_frame.T
        return RigidTransform.from_pose(R, nominal_o - R @ centres[o])

    return datum


def prior_pose(
    centres: np.ndarray, normal: np.ndarray, origin_mm: tuple[float, float], turn_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """A rough part -> ref pose (R_ref_part, t_ref_part) from a station's prior, given in the
    plane of its measured hole centres (N, 3) ref with unit normal (3,) towards the camera.

    The plane's frame has its origin where the reference camera's optical axis meets the
    plane, X along the camera's x axis (image right) and Y along image up, so the prior reads
    as the user sees the part: its origin ``origin_mm`` (X, Y) from the image centre, and
    ``turn_deg`` its turn from image right towards image up.
    """
    x = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    x /= np.linalg.norm(x)
    R_ref_plane = np.column_stack([x, np.cross(normal, x), normal])
    foot = np.array([0.0, 0.0, (normal @ centres.mean(axis=0)) / normal[2]])
    a = np.deg2rad(turn_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return R_ref_plane @ Rz, foot + R_ref_plane @ np.array([*origin_mm, 0.0])
