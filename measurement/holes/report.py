"""The recipe's features of a stitched hole array in the part frame: true position,
coordinates and diameter per hole, pitch between neighbours, flatness of the centres; with
standard uncertainties propagated from the stitched centres through the part frame."""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from measurement.errors import DegenerateFit
from measurement.fitting import fit_plane
from measurement.holes.stitch import Datum, Layout

NEIGHBOUR_FACTOR = 1.25
STEP_MM = 1e-5


def neighbour_pairs(layout: Layout) -> tuple[tuple[str, str], ...]:
    """Pairs of neighbouring holes: nominally no farther apart than 1.25 x the larger of the
    two holes' nearest-neighbour distances (a grid's rows and columns, not its diagonals)."""
    p = layout.positions
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    i, j = np.nonzero(np.triu(d <= NEIGHBOUR_FACTOR * np.maximum.outer(nearest, nearest), 1))
    return tuple((layout.ids[a], layout.ids[b]) for a, b in zip(i, j, strict=True))


@dataclass(frozen=True, eq=False)
class ArrayFeatures:
    """Feature values by name (mm), as functions of the stitched centres, with their joint
    covariance, standard uncertainties and the calibration's share of them (zero without a
    shared covariance)."""

    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    u_calibration: np.ndarray

    @property
    def uncertainties(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None))

    def centre(self, hole: str) -> tuple[np.ndarray, np.ndarray]:
        """A hole's (x, y, z) in the part frame and their 3 x 3 covariance."""
        k = self.names.index(f"hole_{hole}.x")
        return self.values[k : k + 3], self.covariance[k : k + 3, k : k + 3]


def _values(
    centres: np.ndarray,
    datum: Datum,
    nominal: np.ndarray,
    pitch_index: np.ndarray,
    with_flatness: bool,
) -> np.ndarray:
    """(per hole: true position, x, y, z), then pitches, then flatness, from the stitched
    centres (K, 3)."""
    part = datum(centres).apply(centres)
    dev = part[:, :2] - nominal[:, :2]
    per_hole = np.column_stack([2 * np.hypot(dev[:, 0], dev[:, 1]), part])
    pitch = np.linalg.norm(part[pitch_index[:, 0]] - part[pitch_index[:, 1]], axis=1)
    out = [per_hole.ravel(), pitch]
    if with_flatness:
        res = fit_plane(part).residuals
        out.append(np.array([res.max() - res.min()]))
    return np.concatenate(out)


def array_features(
    ids: Sequence[str],
    centres: np.ndarray,
    covariances: np.ndarray,
    layout: Layout,
    datum: Datum,
    pitches: Sequence[tuple[str, str]],
    shared_covariance: np.ndarray | None = None,
) -> ArrayFeatures:
    """Features of the measured holes ``ids`` from their stitched centres (K, 3) and
    covariances (K, 3, 3): per hole ``position`` (true position: twice the radial deviation
    from nominal in the part's XY plane), ``x``, ``y``, ``z``; each measured pitch pair's
    distance; the flatness of the centres (peak-to-valley about their least-squares plane,
    4 holes at least).

    Uncertainties: the features' Jacobian by central differences (the part frame refitted
    each time, so the datum's own uncertainty is in) applied to the block-diagonal covariance
    of the centres, plus ``shared_covariance`` (3K, 3K), what moves all centres together (the
    calibration's share, measurement.holes.sensitivity). Near zero deviation a true position
    is not smooth: its uncertainty there is the linear one of the deviation's direction, an
    underestimate.
    """
    where = {h: k for k, h in enumerate(ids)}
    nominal = layout.positions[layout.index(ids)]
    pairs = [(a, b) for a, b in pitches if a in where and b in where]
    pitch_index = np.array([[where[a], where[b]] for a, b in pairs], dtype=np.intp).reshape(-1, 2)
    flat = len(ids) >= 4
    try:
        values = _values(centres, datum, nominal, pitch_index, flat)
    except DegenerateFit:
        flat = False
        values = _values(centres, datum, nominal, pitch_index, flat)
    x = centres.ravel()
    J = np.empty((values.size, x.size))
    for k in range(x.size):
        step = np.zeros_like(x)
        step[k] = STEP_MM
        up = _values((x + step).reshape(-1, 3), datum, nominal, pitch_index, flat)
        down = _values((x - step).reshape(-1, 3), datum, nominal, pitch_index, flat)
        J[:, k] = (up - down) / (2 * STEP_MM)
    cov = np.zeros((values.size, values.size))
    for k, centre_cov in enumerate(covariances):
        block = J[:, 3 * k : 3 * k + 3]
        cov += block @ centre_cov @ block.T
    shared = np.zeros_like(cov) if shared_covariance is None else J @ shared_covariance @ J.T
    names = [f"hole_{h}.{what}" for h in ids for what in ("position", "x", "y", "z")]
    names += [f"pitch_{a}_{b}" for a, b in pairs]
    if flat:
        names.append("flatness")
    return ArrayFeatures(
        tuple(names), values, cov + shared, np.sqrt(np.clip(np.diag(shared), 0, None))
    )
