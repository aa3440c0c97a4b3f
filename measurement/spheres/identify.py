"""Which measured sphere is which (paper 003): measured centres matched to the artefact's by
their pairwise distances, three at a time, each match confirmed by a rigid fit of the whole
artefact.

Neighbourhood plays no part: any three visible spheres can identify, and a hidden sphere
between two others changes nothing. Every measured triple whose sides (and diameters) match
an artefact triple within the tolerances, under any of its six correspondences, gives a pose
(Kabsch); the mapped artefact then claims the measured points within the length tolerance,
one to one, and is refitted to them twice over. The labelling that claims the most points
wins, if nothing at odds with it claims as many; blobs that are no sphere of the artefact stay
unassigned. The artefact's mirror image is searched too, so that a mirrored reference or
camera order is refused rather than half-fitted.
"""

from dataclasses import dataclass

import numpy as np

from measurement.errors import DegenerateFit, InvalidInput, MeasurementError, PatternNotFound
from measurement.geometry import rigid_transform
from measurement.spheres.artefact import (
    MIRROR,
    PERMUTATIONS,
    SphereArtefact,
    check_tolerances,
    mirror_residual_mm,
    sorted_triples,
)

MAX_POINTS = 100
CHUNK = 1 << 20
"""Point-to-sphere distances held at once while the hypotheses claim their points."""


class TooFewSpheres(PatternNotFound):
    """Fewer than three measured spheres match the artefact."""

    code = "too_few_spheres"


class Collinear(DegenerateFit):
    """The identified spheres lie on one line: the pose is free to turn about it."""

    code = "collinear_spheres"


class Ambiguous(MeasurementError):
    """Two labellings at odds with each other explain as many measured spheres."""

    code = "ambiguous_spheres"


class Mirrored(MeasurementError):
    """The measured spheres fit the artefact's mirror image clearly better than the artefact."""

    code = "mirrored_spheres"


@dataclass(frozen=True, eq=False)
class Identification:
    """sphere: per measured point, the index of the artefact sphere it is (None: no sphere of
    the artefact, a spurious blob or one out of tolerance). R_measured_artefact (3, 3),
    t_measured_artefact (3,): the pose fitted to the identified spheres, x_measured =
    R @ x_artefact + t; residual_rms_mm: that fit's RMS 3-D residual. assigned: the points
    identified; runner_up: the most points a labelling at odds with this one explains (0: none),
    so assigned - runner_up is the identification's lead."""

    sphere: tuple[int | None, ...]
    R_measured_artefact: np.ndarray
    t_measured_artefact: np.ndarray
    residual_rms_mm: float
    assigned: int
    runner_up: int


@dataclass(frozen=True, eq=False)
class _Labelling:
    """labels (M,): artefact sphere per measured point, -1 for none; the pose fitted to them."""

    labels: np.ndarray
    R: np.ndarray
    t: np.ndarray
    rms: float

    @property
    def score(self) -> int:
        return int(np.count_nonzero(self.labels >= 0))


@dataclass(frozen=True, eq=False)
class _Problem:
    """The measured points (M, 3), their diameter compatibility with the spheres (N, M), the
    artefact's centres (N, 3) (or its mirror image's) and the length tolerance."""

    points: np.ndarray
    compatible: np.ndarray
    centres: np.ndarray
    tol: float


def _checked(
    points: np.ndarray, diameters: np.ndarray | None, art: SphereArtefact, tol: float, dtol: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """The points (M, 3) and diameters (M,) as float64, or InvalidInput; the tolerance must
    stay under half the closest spheres' distance, so that no point can match two."""
    check_tolerances(tol, dtol)
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise InvalidInput(f"measured sphere centres must be finite (M, 3) mm, got {p.shape}")
    if len(p) > MAX_POINTS:
        raise InvalidInput(
            f"{len(p)} measured spheres, more than {MAX_POINTS}: pass only the blobs that "
            "could be spheres of the artefact"
        )
    closest = np.min(art.distances()[np.triu_indices(len(art.ids), 1)])
    if tol >= closest / 2:
        raise InvalidInput(
            f"a length tolerance of {tol:g} mm is not under half the artefact's closest centre "
            f"distance ({closest:.1f} mm): one measured sphere could match two"
        )
    if diameters is None:
        return p, None
    d = np.asarray(diameters, dtype=np.float64)
    if d.shape != (len(p),) or not np.isfinite(d).all() or np.any(d <= 0):
        raise InvalidInput(
            f"measured diameters must be {len(p)} positive finite values, one per centre"
        )
    return p, d


def _hypotheses(
    points: np.ndarray,
    diameters: np.ndarray | None,
    art: SphereArtefact,
    tol: float,
    dtol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(measured (H, 3), artefact (H, 3)) index triples, vertex for vertex, whose sides differ
    by less than tol and diameters by less than dtol. Artefact triples are looked up by their
    longest side, then checked on all sides and every correspondence."""
    mi, ms = sorted_triples(points)
    ai, asides = sorted_triples(art.centres)
    order = np.argsort(asides[:, 2], kind="stable")
    ai, asides = ai[order], asides[order]
    lo = np.searchsorted(asides[:, 2], ms[:, 2] - tol, side="right")
    counts = np.maximum(np.searchsorted(asides[:, 2], ms[:, 2] + tol, side="left") - lo, 0)
    q = np.repeat(np.arange(len(ms)), counts)
    a = lo[q] + np.arange(len(q)) - np.repeat(np.cumsum(counts) - counts, counts)
    near = (np.abs(ms[q] - asides[a]) < tol).all(axis=1)
    q, a = q[near], a[near]
    # measured vertex k <-> artefact vertex perm[k], whose opposite sides must agree
    m_idx = np.repeat(mi[q], len(PERMUTATIONS), axis=0)
    a_idx = ai[a][:, PERMUTATIONS].reshape(-1, 3)
    m_sides = np.repeat(ms[q], len(PERMUTATIONS), axis=0)
    ok = (np.abs(m_sides - asides[a][:, PERMUTATIONS].reshape(-1, 3)) < tol).all(axis=1)
    if diameters is not None:
        ok &= (np.abs(diameters[m_idx] - art.diameters[a_idx]) < dtol).all(axis=1)
    return m_idx[ok], a_idx[ok]


def _triple_poses(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch for H triples at once, source (H, 3, 3) onto target (H, 3, 3): proper rotations
    (H, 3, 3) and translations (H, 3)."""
    mu_s, mu_t = source.mean(axis=1), target.mean(axis=1)
    cov = np.einsum("hki,hkj->hij", target - mu_t[:, None], source - mu_s[:, None])
    U, _, Vt = np.linalg.svd(cov)
    U[:, :, 2] *= np.sign(np.linalg.det(U) * np.linalg.det(Vt))[:, None]
    R = U @ Vt
    return R, mu_t - np.einsum("hij,hj->hi", R, mu_s)


def _assign(mapped: np.ndarray, problem: _Problem) -> np.ndarray:
    """(H, M) labels: each mapped artefact (H, N, 3) claims the measured points within the
    tolerance and of a compatible diameter, one to one (mutual nearest); -1 for none."""
    d = np.linalg.norm(mapped[:, :, None] - problem.points[None, None], axis=3)  # (H, N, M)
    d = np.where(problem.compatible & (d < problem.tol), d, np.inf)
    sphere = d.argmin(axis=1)  # (H, M)
    h, m = np.indices(sphere.shape)
    mutual = np.isfinite(d[h, sphere, m]) & (d.argmin(axis=2)[h, sphere] == m)
    return np.where(mutual, sphere, -1)


def _mapped(R: np.ndarray, t: np.ndarray, centres: np.ndarray) -> np.ndarray:
    return np.einsum("hij,nj->hni", R, centres) + t[:, None]


def _rms(labels: np.ndarray, R: np.ndarray, t: np.ndarray, problem: _Problem) -> float:
    seen = labels >= 0
    r = problem.points[seen] - (problem.centres[labels[seen]] @ R.T + t)
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def _refit(labels: np.ndarray, problem: _Problem) -> _Labelling | None:
    """The labels with the pose fitted to all their points; None where those points leave it
    undetermined (collinear: refused later, on the best labelling)."""
    seen = labels >= 0
    try:
        fit = rigid_transform(problem.centres[labels[seen]], problem.points[seen])
    except DegenerateFit:
        return None
    R, t = fit.R_target_source, fit.t_target_source
    return _Labelling(labels, R, t, _rms(labels, R, t, problem))


def _refined(start: _Labelling, problem: _Problem) -> _Labelling:
    """A triple's labelling refitted on all its points, reassigned, and refitted once more."""
    first = _refit(start.labels, problem)
    if first is None:
        return start
    labels = _assign(_mapped(first.R[None], first.t[None], problem.centres), problem)[0]
    if np.count_nonzero(labels >= 0) < 3 or np.array_equal(labels, first.labels):
        return first
    return _refit(labels, problem) or first


def _within_any(labels: np.ndarray, others: np.ndarray) -> bool:
    """Some row of others (K, M) assigns every point labels assigns to the same sphere."""
    seen = labels >= 0
    return bool(np.any(np.all(others[:, seen] == labels[seen], axis=1)))


def _search(problem: _Problem, hyp_m: np.ndarray, hyp_a: np.ndarray) -> list[_Labelling]:
    """The distinct labellings the hypotheses lead to (three points or more), best first: most
    points, then the smallest residual."""
    if not len(hyp_m):
        return []
    R, t = _triple_poses(problem.centres[hyp_a], problem.points[hyp_m])
    step = max(1, CHUNK // (len(problem.centres) * len(problem.points)))
    labels = np.concatenate(
        [
            _assign(_mapped(R[k : k + step], t[k : k + step], problem.centres), problem)
            for k in range(0, len(R), step)
        ]
    )
    unique, first = np.unique(labels, axis=0, return_index=True)
    scores = np.count_nonzero(unique >= 0, axis=1)
    found: dict[bytes, _Labelling] = {}
    finals = np.empty_like(unique)
    # largest first: a labelling within one already found refines to it again, so is skipped
    for k in np.argsort(-scores, kind="stable"):
        lab, h = unique[k], first[k]
        if scores[k] < 3 or _within_any(lab, finals[: len(found)]):
            continue
        start = _Labelling(lab, R[h], t[h], _rms(lab, R[h], t[h], problem))
        only_triple = start.score == 3 and np.array_equal(lab[hyp_m[h]], hyp_a[h])
        final = start if only_triple else _refined(start, problem)
        key = final.labels.tobytes()
        if key not in found:
            finals[len(found)] = final.labels
        if key not in found or final.rms < found[key].rms:
            found[key] = final
    return sorted(found.values(), key=lambda c: (-c.score, c.rms))


def _proper_rms(labels: np.ndarray, problem: _Problem) -> float:
    """RMS residual of the best proper fit of these labels' spheres to their points."""
    seen = labels >= 0
    fit = rigid_transform(problem.centres[labels[seen]], problem.points[seen])
    return float(np.sqrt(np.mean(np.sum(fit.residuals**2, axis=1))))


def _agrees(best: _Labelling, other: _Labelling, problem: _Problem) -> bool:
    """other is no rival of best: it names no point or sphere differently, and what it adds
    fits best's points under one pose within twice the tolerance (a refit's slack)."""
    b, o = best.labels, other.labels
    both = (b >= 0) & (o >= 0)
    if np.any(b[both] != o[both]):
        return False
    union = np.where(b >= 0, b, o)
    claimed = union[union >= 0]
    if len(np.unique(claimed)) < len(claimed):
        return False
    if np.all(o[b < 0] < 0):
        return True
    seen = union >= 0
    fit = rigid_transform(problem.centres[union[seen]], problem.points[seen])
    return bool(np.linalg.norm(fit.residuals, axis=1).max() < 2 * problem.tol)


def _runner_up(found: list[_Labelling], problem: _Problem) -> _Labelling | None:
    return next((c for c in found[1:] if not _agrees(found[0], c, problem)), None)


def _is_mirrored(proper: list[_Labelling], mirror: list[_Labelling], problem: _Problem) -> bool:
    """The mirror image explains more points, ones no proper pose fits within half the
    tolerance; or as many, with less than half the best proper residual, itself above half the
    tolerance (both small: a near-planar artefact, whose mirror image is itself turned)."""
    if not mirror:
        return False
    m, score = mirror[0], proper[0].score if proper else 0
    if m.score > score:
        try:
            return _proper_rms(m.labels, problem) > problem.tol / 2
        except DegenerateFit:
            return False
    return m.score == score and proper[0].rms > max(2 * m.rms, problem.tol / 2)


def _describe(labels: np.ndarray, ids: tuple[str, ...]) -> str:
    return ", ".join(f"{k}->{ids[s]}" for k, s in enumerate(labels) if s >= 0)


def _usable(
    proper: list[_Labelling], m: int, art: SphereArtefact, tol: float, dtol: float
) -> _Labelling:
    """The best labelling, or TooFewSpheres or Collinear where it cannot give a pose."""
    if not proper:
        raise TooFewSpheres(
            f"fewer than 3 of the {m} measured spheres match the artefact within {tol:g} mm "
            f"(lengths) and {dtol:g} mm (diameters): check that at least three of its spheres "
            "are seen and that the recipe names this artefact"
        )
    best = proper[0]
    spheres = best.labels[best.labels >= 0]
    c = art.centres[spheres]
    sv = np.linalg.svd(c - c.mean(axis=0), compute_uv=False)
    spread = float(np.sqrt(np.sum(sv[1:] ** 2) / len(c)))
    if spread < tol:
        raise Collinear(
            f"the identified spheres {', '.join(art.ids[s] for s in spheres)} lie on one line "
            f"(within {spread:.3f} mm RMS, under the {tol:g} mm tolerance): the pose is free "
            "to turn about it; make a sphere off that line visible"
        )
    return best


def identify(
    points: np.ndarray,
    diameters: np.ndarray | None,
    artefact: SphereArtefact,
    length_tolerance_mm: float = 1.0,
    diameter_tolerance_mm: float = 2.5,
) -> Identification:
    """Which artefact sphere each measured centre (M, 3) mm is, from pairwise distances and,
    where given, measured diameters (M,) mm; a spurious point stays unassigned.

    Raises InvalidInput for bad inputs; Mirrored where the artefact's mirror image fits clearly
    better (a mirrored reference or camera order); TooFewSpheres below three identified;
    Collinear where they lie on a line; Ambiguous where a labelling at odds with the best
    explains as many points (design_check says which triples an artefact confuses).
    """
    tol, dtol = length_tolerance_mm, diameter_tolerance_mm
    pts, diam = _checked(points, diameters, artefact, tol, dtol)
    compatible = (
        np.ones((len(artefact.ids), len(pts)), dtype=bool)
        if diam is None
        else np.abs(artefact.diameters[:, None] - diam[None]) < dtol
    )
    problem = _Problem(pts, compatible, artefact.centres, tol)
    hyp_m, hyp_a = _hypotheses(pts, diam, artefact, tol, dtol)
    proper = _search(problem, hyp_m, hyp_a)
    if mirror_residual_mm(artefact) is not None:
        mirror = _search(_Problem(pts, compatible, artefact.centres * MIRROR, tol), hyp_m, hyp_a)
        if _is_mirrored(proper, mirror, problem):
            m = mirror[0]
            raise Mirrored(
                f"the spheres match the artefact's mirror image ({m.score} spheres, "
                f"{m.rms:.3f} mm RMS) clearly better than the artefact "
                f"({proper[0].score if proper else 0} spheres): the artefact's reference data "
                "or the camera order is mirrored; check the CMM report's axes and the rig's "
                "camera order"
            )
    best = _usable(proper, len(pts), artefact, tol, dtol)
    rival = _runner_up(proper, problem)
    if rival is not None and rival.score >= best.score:
        raise Ambiguous(
            f"the measured spheres fit the artefact two ways ({best.score} and {rival.score} "
            f"spheres; measured point->sphere id): {_describe(best.labels, artefact.ids)} or "
            f"{_describe(rival.labels, artefact.ids)}; make more spheres visible, or use an "
            "artefact whose triples differ (design_check)"
        )
    R, t = best.R.copy(), best.t.copy()
    R.setflags(write=False)
    t.setflags(write=False)
    return Identification(
        tuple(int(s) if s >= 0 else None for s in best.labels),
        R,
        t,
        best.rms,
        best.score,
        rival.score if rival is not None else 0,
    )
