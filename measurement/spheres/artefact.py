"""The sphere artefact's calibrated reference (paper 003): the CMM report it is read from, and
the check of its design, the margins its identification from any three spheres relies on.

Lengths are mm in the artefact frame. A triple of spheres is named by its sorted side lengths
(``sorted_triples``): that key is the same under any rigid motion, a mirror included, so the
margins here hold for every pose.
"""

import csv
import io
import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from measurement.csv_text import decoded, delimiter, number, rows
from measurement.errors import InvalidInput
from measurement.geometry import rigid_transform

COLUMNS = ("id", "x", "y", "z", "diameter")
MAX_SPHERES = 200
MAX_BYTES = 1 << 20
DIAMETER_CLASS_MM = 0.5
PLANAR_MM = 1e-3
MAX_WARNINGS = 5
PERMUTATIONS = np.array(list(itertools.permutations(range(3))), dtype=np.intp)
"""(6, 3) the vertex correspondences of two triples; row 0 is the identity."""

MIRROR = np.array([-1.0, 1.0, 1.0])
"""x -> -x: the mirror image of the artefact, the frame a mirrored reference or camera order
would give."""


def _frozen(values: np.ndarray) -> np.ndarray:
    out = np.array(values, dtype=np.float64)
    out.setflags(write=False)
    return out


def id_problem(name: object) -> str | None:
    """Why name cannot be a sphere id (it must survive a CSV round trip), or None."""
    if not isinstance(name, str) or not name:
        return "is empty or not text"
    if name != name.strip() or not name.isprintable():
        return "has surrounding spaces or control characters"
    return None


@dataclass(frozen=True, eq=False)
class SphereArtefact:
    """ids (N,) unique sphere names, centres (N, 3) mm and diameters (N,) mm in the artefact
    frame, as calibrated (a CMM). Read-only float64 arrays; InvalidInput where they could not
    describe real spheres that fix a pose (fewer than 3, overlapping, all on one line)."""

    ids: tuple[str, ...]
    centres: np.ndarray
    diameters: np.ndarray

    def __post_init__(self) -> None:
        centres = np.asarray(self.centres, dtype=np.float64)
        diameters = np.asarray(self.diameters, dtype=np.float64)
        ids = tuple(self.ids)
        if centres.ndim != 2 or centres.shape[1] != 3 or len(centres) < 3:
            raise InvalidInput(f"centres must be (N, 3) with N >= 3 spheres, got {centres.shape}")
        if diameters.shape != (len(centres),) or len(ids) != len(centres):
            raise InvalidInput(
                f"{len(ids)} ids, {diameters.shape} diameters for {len(centres)} centres: "
                "every sphere needs one id, one centre and one diameter"
            )
        if not (np.isfinite(centres).all() and np.isfinite(diameters).all()):
            raise InvalidInput("sphere centres and diameters must be finite")
        if np.any(diameters <= 0):
            raise InvalidInput(f"sphere {ids[int(np.argmin(diameters))]!r}: diameter must be > 0")
        _check_ids(ids)
        _check_geometry(ids, centres, diameters)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "centres", _frozen(centres))
        object.__setattr__(self, "diameters", _frozen(diameters))

    def distances(self) -> np.ndarray:
        """(N, N) centre-to-centre distances, mm."""
        return np.linalg.norm(self.centres[:, None] - self.centres[None], axis=2)


def _check_ids(ids: tuple[str, ...]) -> None:
    for name in ids:
        if (problem := id_problem(name)) is not None:
            raise InvalidInput(f"sphere id {name!r} {problem}")
    if len(set(ids)) != len(ids):
        dup = next(name for name in ids if ids.count(name) > 1)
        raise InvalidInput(f"sphere id {dup!r} is used twice: every sphere needs its own id")


def _check_geometry(ids: tuple[str, ...], centres: np.ndarray, diameters: np.ndarray) -> None:
    """Spheres cannot overlap; centres on one line leave the pose free to turn about it."""
    gap = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    reach = (diameters[:, None] + diameters[None]) / 2
    i, j = np.triu_indices(len(centres), 1)
    bad = np.flatnonzero(gap[i, j] < reach[i, j])
    if len(bad):
        a, b = i[bad[0]], j[bad[0]]
        raise InvalidInput(
            f"spheres {ids[a]!r} and {ids[b]!r} overlap: their centres are {gap[a, b]:.3f} mm "
            f"apart, less than their radii's sum {reach[a, b]:.3f} mm; check the reference's "
            "columns and units"
        )
    sv = np.linalg.svd(centres - centres.mean(axis=0), compute_uv=False)
    if sv[1] <= 1e-6 * sv[0]:
        raise InvalidInput(
            "the sphere centres lie on one line, about which a pose would be free to turn: "
            "an artefact needs spheres off that line"
        )


def sorted_triples(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every triple of the points (N, 3): indices (T, 3), each row ordered so that the sides
    opposite its vertices ascend, and those sides (T, 3). The sorted sides name a triangle up
    to congruence; a mismatch of at most e in every side under some correspondence is a
    mismatch of at most e between the sorted sides, so they are the key to look triples up by."""
    n = len(points)
    flat = itertools.chain.from_iterable(itertools.combinations(range(n), 3))
    idx = np.fromiter(flat, dtype=np.intp).reshape(-1, 3)
    p = points[idx]  # (T, 3, 3)
    opposite = np.linalg.norm(p[:, [1, 0, 0]] - p[:, [2, 2, 1]], axis=2)
    order = np.argsort(opposite, axis=1, kind="stable")
    return np.take_along_axis(idx, order, 1), np.take_along_axis(opposite, order, 1)


def mirror_residual_mm(art: SphereArtefact) -> float | None:
    """RMS residual of the best proper rigid fit of the centres onto their mirror image, the
    labels kept: how far a mirrored reference would stand out. None for a planar artefact,
    whose mirror image is itself turned over (nothing to tell apart)."""
    fit = rigid_transform(art.centres, art.centres * MIRROR)
    rms = float(np.sqrt(np.mean(np.sum(fit.residuals**2, axis=1))))
    return None if rms <= PLANAR_MM else rms


# --- the CMM report --------------------------------------------------------------------------


def _columns(header: list[str], line: int) -> dict[str, int]:
    names = [name.strip().lower() for name in header]
    for col in COLUMNS:
        if names.count(col) > 1:
            raise InvalidInput(f"line {line}: column {col!r} appears twice in the header")
    missing = [col for col in COLUMNS if col not in names]
    if missing:
        raise InvalidInput(
            f"the header row lacks column(s) {', '.join(missing)}: the CMM report needs a "
            f"first row naming {', '.join(COLUMNS)} (mm), got {', '.join(names)[:200]!r}"
        )
    return {col: names.index(col) for col in COLUMNS}


def _number(text: str, col: str, line: int, decimal_comma: bool) -> float:
    try:
        value = number(text, decimal_comma)
    except ValueError:
        raise InvalidInput(f"line {line}: {col} {text[:40]!r} is not a number") from None
    if not np.isfinite(value):
        raise InvalidInput(f"line {line}: {col} {text[:40]!r} is not a finite number")
    return value


def _row(
    row: list[str], columns: dict[str, int], line: int, decimal_comma: bool
) -> tuple[str, list[float]]:
    """(id, [x, y, z, diameter]) of one data row, or InvalidInput naming its line."""
    fields = {}
    for col, k in columns.items():
        if k >= len(row) or not row[k].strip():
            raise InvalidInput(f"line {line}: the {col} column is missing or empty")
        fields[col] = row[k].strip()
    name = fields["id"]
    if (problem := id_problem(name)) is not None:
        raise InvalidInput(f"line {line}: id {name[:40]!r} {problem}")
    values = [_number(fields[col], col, line, decimal_comma) for col in COLUMNS[1:]]
    if values[3] <= 0:
        raise InvalidInput(f"line {line}: diameter {fields['diameter'][:40]} must be > 0 mm")
    return name, values


def _records(text: str) -> list[tuple[str, list[float]]]:
    """(id, [x, y, z, diameter]) of every data row, blank rows skipped."""
    semicolons = delimiter(text) == ";"
    columns: dict[str, int] | None = None
    seen: dict[str, int] = {}
    records: list[tuple[str, list[float]]] = []
    for line, row in rows(text, "CMM report"):
        if columns is None:
            columns = _columns(row, line)
            continue
        if len(records) == MAX_SPHERES:
            raise InvalidInput(f"line {line}: more than {MAX_SPHERES} spheres in the report")
        name, values = _row(row, columns, line, semicolons)
        if name in seen:
            raise InvalidInput(f"line {line}: id {name!r} is already on line {seen[name]}")
        seen[name] = line
        records.append((name, values))
    if columns is None:
        raise InvalidInput(
            f"the CMM report is empty: it needs a header row naming {', '.join(COLUMNS)}"
        )
    if not records:
        raise InvalidInput("the CMM report has no sphere rows under its header")
    return records


def parse_cmm_csv(content: bytes) -> SphereArtefact:
    """The artefact from a CMM report: CSV (comma or semicolon separated, UTF-8 with or without
    a BOM) whose header row names id, x, y, z, diameter (mm; any case and order, other
    columns ignored). Untrusted input: anything wrong is an InvalidInput naming its line."""
    records = _records(decoded(content, "CMM report", MAX_BYTES))
    values = np.array([v for _, v in records])
    return SphereArtefact(tuple(name for name, _ in records), values[:, :3], values[:, 3])


def to_csv(art: SphereArtefact) -> str:
    """The artefact as a CMM report parse_cmm_csv reads back exactly (shortest round-trip
    decimals)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    for name, c, d in zip(art.ids, art.centres, art.diameters, strict=True):
        writer.writerow([name, *(repr(float(v)) for v in (*c, d))])
    return out.getvalue()


# --- the design check ------------------------------------------------------------------------


@dataclass(frozen=True)
class DesignCheck:
    """The smallest margins identification relies on, mm.

    triangle_margin_mm: how close two labellings of three spheres come to being congruent with
    compatible diameters: the largest side difference under the best correspondence, over
    every pair of triples and every triple against itself relabelled (inf: none compatible);
    triangle_pair: those triples' ids, in corresponding order. distance_gap_mm: the smallest
    difference between two centre distances, of distance_pair. diameter_gap_mm: between the
    closest two diameter classes (inf: one class). mirror_margin_mm: mirror_residual_mm
    (None: planar). ok: no two labellings can both match within the tolerances; warnings:
    what falls short, in words.
    """

    triangle_margin_mm: float
    triangle_pair: tuple[tuple[str, str, str], tuple[str, str, str]] | None
    distance_gap_mm: float
    distance_pair: tuple[tuple[str, str], tuple[str, str]]
    diameter_gap_mm: float
    mirror_margin_mm: float | None
    ok: bool
    warnings: tuple[str, ...]


def _pair_margins(
    sides: np.ndarray, diam: np.ndarray, pairs: np.ndarray, perms: np.ndarray, dmax: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per pair of triples (P, 2): the smallest largest-side difference over the
    correspondences perms (K, 3) whose diameters all differ by less than dmax (inf: none), and
    the index into perms that gives it."""
    a, b = pairs[:, 0], pairs[:, 1]
    side_diff = np.abs(sides[a][:, None] - sides[b][:, perms]).max(axis=2)  # (P, K)
    compatible = (np.abs(diam[a][:, None] - diam[b][:, perms]) < dmax).all(axis=2)
    margin = np.where(compatible, side_diff, np.inf)
    k = margin.argmin(axis=1)
    return margin[np.arange(len(pairs)), k], k


@dataclass(frozen=True, eq=False)
class _Triples:
    """Every triple of the artefact: indices (T, 3) and sorted sides (T, 3) (sorted_triples),
    diameters (T, 3) vertex for vertex, and a k-d tree of the sides."""

    idx: np.ndarray
    sides: np.ndarray
    diam: np.ndarray
    tree: cKDTree

    @classmethod
    def of(cls, art: SphereArtefact) -> "_Triples":
        idx, sides = sorted_triples(art.centres)
        return cls(idx, sides, art.diameters[idx], cKDTree(sides))

    def pairs_within(
        self, radius: float, dmax: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(margins (P,), triples (P, 3), their corresponding triples (P, 3), complete) of
        the labelling pairs within radius: each triple against itself relabelled, and the
        pairs of distinct triples whose sorted sides differ by at most radius (a lower bound
        of the margin under any correspondence); complete: every pair was examined."""
        others = self.tree.query_pairs(radius, p=np.inf, output_type="ndarray").reshape(-1, 2)
        complete = 2 * len(others) == len(self.idx) * (len(self.idx) - 1)
        # a relabelling moves some side onto a neighbour in sorted order, so a triple whose
        # sides all differ by more than radius matches itself no closer
        near_equal = np.diff(self.sides, axis=1).min(axis=1) <= radius
        own = np.arange(len(self.idx)) if complete else np.flatnonzero(near_equal)
        selves = np.repeat(own, 2).reshape(-1, 2)
        m1, k1 = _pair_margins(self.sides, self.diam, selves, PERMUTATIONS[1:], dmax)
        m2, k2 = _pair_margins(self.sides, self.diam, others, PERMUTATIONS, dmax)
        pairs = np.vstack([selves, others])
        perms = np.concatenate([PERMUTATIONS[1:][k1], PERMUTATIONS[k2]])
        second = np.take_along_axis(self.idx[pairs[:, 1]], perms, axis=1)
        return np.concatenate([m1, m2]), self.idx[pairs[:, 0]], second, complete


def _closest_triples(triples: _Triples, dmax: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(margin, triple (3,), its corresponding triple (3,)) of the closest two labellings of
    three spheres, searched within a growing radius, so a large artefact stays cheap."""
    radius = 1.0
    while True:
        margin, first, second, complete = triples.pairs_within(radius, dmax)
        if complete or (len(margin) and margin.min() <= radius):
            k = int(margin.argmin())
            return float(margin[k]), first[k], second[k]
        radius *= 2


def _triple_warnings(triples: _Triples, ids: tuple[str, ...], tol: float, dmax: float) -> list[str]:
    """One warning for each pair of labellings closer than twice the length tolerance, the
    closest first, at most MAX_WARNINGS of them."""
    margin, first, second, _ = triples.pairs_within(2 * tol, dmax)
    close = np.flatnonzero(margin < 2 * tol)
    close = close[np.argsort(margin[close], kind="stable")]
    out = []
    for k in close[:MAX_WARNINGS]:
        a, b = ",".join(ids[i] for i in first[k]), ",".join(ids[i] for i in second[k])
        which = (
            f"triple ({a}) matches itself relabelled ({b})"
            if set(first[k]) == set(second[k])
            else f"triples ({a}) and ({b}) match"
        )
        out.append(
            f"{which} to within {margin[k]:.3f} mm with compatible diameters: with only those "
            f"spheres visible, identification needs length errors under {margin[k] / 2:.3f} "
            f"mm; the recipe's length tolerance is {tol:g} mm"
        )
    if len(close) > MAX_WARNINGS:
        out.append(f"and {len(close) - MAX_WARNINGS} more such pairs of triples")
    return out


def _distance_gap(d: np.ndarray) -> tuple[float, tuple[int, int], tuple[int, int]]:
    i, j = np.triu_indices(len(d), 1)
    order = np.argsort(d[i, j], kind="stable")
    gaps = np.diff(d[i, j][order])
    k = int(gaps.argmin())
    first, second = order[k], order[k + 1]
    return float(gaps[k]), (i[first], j[first]), (i[second], j[second])


def _diameter_gap(diameters: np.ndarray) -> tuple[float, float, float]:
    """(gap, lower, upper): the closest diameters of two different classes (diameters within
    DIAMETER_CLASS_MM of each other are one class); inf, nan, nan for a single class."""
    d = np.sort(diameters)
    steps = np.diff(d)
    between = np.flatnonzero(steps > DIAMETER_CLASS_MM)
    if not len(between):
        return np.inf, np.nan, np.nan
    k = between[np.argmin(steps[between])]
    return float(steps[k]), float(d[k]), float(d[k + 1])


def _names(ids: tuple[str, ...], triple: np.ndarray) -> tuple[str, str, str]:
    return ids[triple[0]], ids[triple[1]], ids[triple[2]]


def check_tolerances(length_tolerance_mm: float, diameter_tolerance_mm: float) -> None:
    """InvalidInput unless both tolerances are positive, finite mm."""
    for name, value in (("length", length_tolerance_mm), ("diameter", diameter_tolerance_mm)):
        if not (np.isfinite(value) and value > 0):
            raise InvalidInput(f"the {name} tolerance must be a positive number of mm, got {value}")


def design_check(
    art: SphereArtefact, length_tolerance_mm: float = 1.0, diameter_tolerance_mm: float = 2.5
) -> DesignCheck:
    """Whether any three visible spheres identify themselves under the recipe's tolerances,
    and where not, which spheres and by how much: two labellings can both match a measurement
    only where their sides differ by less than twice the length tolerance and their diameters
    by less than twice the diameter tolerance (the matcher's tests are strict)."""
    check_tolerances(length_tolerance_mm, diameter_tolerance_mm)
    names, dmax = art.ids, 2 * diameter_tolerance_mm
    triples = _Triples.of(art)
    margin, t1, t2 = _closest_triples(triples, dmax)
    d_gap, p1, p2 = _distance_gap(art.distances())
    c_gap, lower, upper = _diameter_gap(art.diameters)
    mirror = mirror_residual_mm(art)
    warnings = _triple_warnings(triples, names, length_tolerance_mm, dmax)
    if c_gap < 2 * diameter_tolerance_mm:
        warnings.append(
            f"diameters {lower:g} mm and {upper:g} mm are only {c_gap:.3f} mm apart: a measured "
            f"diameter can match both unless its error stays under {c_gap / 2:.3f} mm; the "
            f"recipe's diameter tolerance is {diameter_tolerance_mm:g} mm"
        )
    if mirror is not None and mirror < length_tolerance_mm / 2:
        warnings.append(
            f"the artefact's mirror image fits it to {mirror:.3f} mm RMS, under half the "
            f"{length_tolerance_mm:g} mm length tolerance: a mirrored reference or camera "
            "order could go unnoticed"
        )
    return DesignCheck(
        triangle_margin_mm=margin,
        triangle_pair=None if np.isinf(margin) else (_names(names, t1), _names(names, t2)),
        distance_gap_mm=d_gap,
        distance_pair=((names[p1[0]], names[p1[1]]), (names[p2[0]], names[p2[1]])),
        diameter_gap_mm=c_gap,
        mirror_margin_mm=mirror,
        ok=margin >= 2 * length_tolerance_mm and c_gap >= 2 * diameter_tolerance_mm,
        warnings=tuple(warnings),
    )
