"""Sphere centres in the rig frame from their cones in three or more views.

Each view's cone gives the image of the sphere's centre (its axis projected) with a
covariance; the outlines are matched across views by their triangulated centres' reprojection
and the sphere radius each view implies, then the centre is triangulated over every view
that saw the sphere (measurement.geometry.triangulate: maximum likelihood in pixels). The
radius follows from the cone angle and the centre's distance, R = d sin(alpha), per view.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from measurement.camera import project_points
from measurement.errors import MeasurementError
from measurement.geometry import PosedCamera, triangulate
from measurement.pose import camera_centre
from measurement.spheres.cone import Cone, fit_cone

MATCH_PX = 4.0  # a calibration good to a few tenths of a pixel leaves matches well inside
MATCH_RADIUS = 0.08  # relative difference of the radii two views imply for one sphere


@dataclass(frozen=True, eq=False)
class SphereTrack:
    """One sphere seen in several views: the cone index in each view's list, by role."""

    cones: Mapping[str, int]


@dataclass(frozen=True, eq=False)
class MeasuredSphere:
    """A sphere's centre (3,) mm in the rig frame with its covariance (3, 3) from the image
    noise alone; diameter and its standard uncertainty (the views' scatter) mm; chi2 of the
    views' reprojection residuals on their covariances, on 2K - 3 dof; the cones by role."""

    centre: np.ndarray
    covariance: np.ndarray
    diameter: float
    diameter_u: float
    chi2: float
    dof: int
    cones: Mapping[str, Cone]


def _triangulated(
    cones: Mapping[str, Cone], cameras: Mapping[str, PosedCamera]
) -> tuple[np.ndarray, np.ndarray, float]:
    roles = list(cones)
    posed = [cameras[r] for r in roles]
    px = [cones[r].centre_image(cameras[r][0])[None] for r in roles]
    cov = np.stack([cones[r].centre_image_covariance(cameras[r][0])[None] for r in roles])
    tri = triangulate(px, posed, point_covariances=cov, min_ray_angle_deg=2.0)
    res = tri.residuals[:, 0]
    chi2 = float(sum(r @ np.linalg.solve(c[0], r) for r, c in zip(res, cov, strict=True)))
    return tri.points[0], tri.covariances[0], chi2


def _radii(
    centre: np.ndarray, cones: Mapping[str, Cone], cameras: Mapping[str, PosedCamera]
) -> np.ndarray:
    return np.array(
        [
            np.linalg.norm(centre - camera_centre(cameras[r][1], cameras[r][2]))
            * np.sin(cones[r].half_angle)
            for r in cones
        ]
    )


def _consistent(
    cones: Mapping[str, Cone], cameras: Mapping[str, PosedCamera]
) -> tuple[np.ndarray, float] | None:
    """The centre and the worst reprojection (px) where the views agree on one sphere."""
    try:
        centre, _, _ = _triangulated(cones, cameras)
    except (MeasurementError, np.linalg.LinAlgError):  # two outlines of different spheres
        return None
    worst = 0.0
    for r, cone in cones.items():
        cam, R, t = cameras[r]
        seen = cone.centre_image(cam)
        proj = project_points((R @ centre + t)[None], cam)[0]
        worst = max(worst, float(np.linalg.norm(proj - seen)))
    radii = _radii(centre, cones, cameras)
    if worst > MATCH_PX or np.ptp(radii) > MATCH_RADIUS * np.mean(radii):
        return None
    return centre, worst


def _rays(cones: Sequence[Cone], camera: PosedCamera) -> tuple[np.ndarray, np.ndarray]:
    """The camera's centre (3,) and its cones' axes (n, 3) in the rig frame."""
    _, R, t = camera
    axes = np.array([c.axis for c in cones]).reshape(-1, 3)
    return camera_centre(R, t), axes @ R


def _near_pairs(
    a: PosedCamera, ca: Sequence[Cone], b: PosedCamera, cb: Sequence[Cone]
) -> list[tuple[int, int]]:
    """Pairs of cones whose axes pass within MATCH_PX (at a's focal length) of each other
    in front of both cameras: the cheap test before the triangulation's."""
    (oa, ua), (ob, ub) = _rays(ca, a), _rays(cb, b)
    if not len(ua) or not len(ub):
        return []
    w0 = oa - ob
    bb = ua @ ub.T  # (na, nb)
    d, e = (ua @ w0)[:, None], (ub @ w0)[None, :]
    den = np.maximum(1 - bb**2, 1e-12)
    s_a, s_b = (bb * e - d) / den, (e - bb * d) / den
    gap = np.linalg.norm(
        (oa + s_a[..., None] * ua[:, None]) - (ob + s_b[..., None] * ub[None, :]), axis=2
    )
    f = a[0].camera_matrix[0, 0]
    ok = (s_a > 0) & (s_b > 0) & (gap < MATCH_PX * np.abs(s_a) / f)
    return [(int(i), int(j)) for i, j in zip(*np.nonzero(ok), strict=True)]


def match(
    cones: Mapping[str, Sequence[Cone]], cameras: Mapping[str, PosedCamera]
) -> list[SphereTrack]:
    """Tracks of the spheres seen by two or more views: every pair of cones in two views
    that agree, grown by the cone of each further view that its centre projects onto, the
    tracks with most views (then the smallest reprojection) kept first, each cone once."""
    roles = list(cones)
    candidates: list[tuple[int, float, dict[str, int]]] = []
    for a_i, a in enumerate(roles):
        for b in roles[a_i + 1 :]:
            for i, j in _near_pairs(cameras[a], cones[a], cameras[b], cones[b]):
                pair = _consistent({a: cones[a][i], b: cones[b][j]}, cameras)
                if pair is None:
                    continue
                track, (centre, worst) = {a: i, b: j}, pair
                for c in roles:
                    if c in track or not cones[c]:
                        continue
                    cam, R, t = cameras[c]
                    seen = np.array([x.centre_image(cam) for x in cones[c]])
                    k = int(
                        np.argmin(
                            np.linalg.norm(
                                seen - project_points((R @ centre + t)[None], cam), axis=1
                            )
                        )
                    )
                    grown = _consistent(
                        {**{r: cones[r][n] for r, n in track.items()}, c: cones[c][k]}, cameras
                    )
                    if grown is not None:
                        track[c], (centre, worst) = k, grown
                candidates.append((len(track), worst, track))
    candidates.sort(key=lambda c: (-c[0], c[1]))
    used: set[tuple[str, int]] = set()
    tracks = []
    for _, _, track in candidates:
        keys = {(r, n) for r, n in track.items()}
        if keys & used:
            continue
        used |= keys
        tracks.append(SphereTrack(track))
    return tracks


def measure_sphere(cones: Mapping[str, Cone], cameras: Mapping[str, PosedCamera]) -> MeasuredSphere:
    """The sphere seen by ``cones`` (two or more views)."""
    centre, cov, chi2 = _triangulated(cones, cameras)
    radii = _radii(centre, cones, cameras)
    u = float(np.std(radii, ddof=1) / np.sqrt(len(radii))) if len(radii) > 1 else 0.0
    return MeasuredSphere(
        centre, cov, float(2 * radii.mean()), 2 * u, chi2, 2 * len(cones) - 3, dict(cones)
    )


def refit_centres(
    points: Sequence[Mapping[str, np.ndarray]], cameras: Mapping[str, PosedCamera]
) -> np.ndarray:
    """Centres (S, 3) of spheres from their rim points (those the cones kept) by role, with
    ``cameras`` (perturbed ones, for the calibration's share)."""
    out = []
    for by_role in points:
        cones = {r: fit_cone(p, cameras[r][0], reject=False) for r, p in by_role.items()}
        out.append(_triangulated(cones, cameras)[0])
    return np.array(out)
