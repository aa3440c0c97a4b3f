"""The job's own redundancy against its stated uncertainty: the two cameras' rays and radii at
each station, and the stitch residuals (measurement.consistency)."""

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from measurement.consistency import Consistency
from measurement.holes.stitch import StationHoles, Stitched

RAYS = "the two cameras' rays to the holes (their reprojection residuals)"
RADII = "the two cameras' hole radii (their differences)"
JOINS = "the stitch residuals (the holes stations share)"


@dataclass(frozen=True)
class Checks:
    """The job's own redundancy against its stated u, pooled over the stations (one
    method, one rig): rays and radii from each station's two views, joins from the stitch;
    each multiplies the u it checks where it rejects it (measurement.consistency)."""

    rays: Consistency
    radii: Consistency
    joins: Consistency | None = None

    @classmethod
    def pooled(
        cls, rays: Sequence[Consistency | None], radii: Sequence[Consistency | None]
    ) -> "Checks":
        """The stations' ray and radius checks (None: a station that failed) pooled."""

        def pool(what: str, checks: Sequence[Consistency | None]) -> Consistency:
            found = [c for c in checks if c is not None]
            return Consistency(what, sum(c.chi2 for c in found), sum(c.dof for c in found))

        return cls(pool(RAYS, rays), pool(RADII, radii))

    @property
    def rims(self) -> Consistency:
        """The check of the rims behind the centres: where the views' radii disagree beyond
        their u, their rims are not what the fit modelled (a wall taken for the rim, say),
        and the centres fitted to the same rims are no surer; else the rays' check."""
        return max(self.rays, self.radii, key=lambda c: c.factor)

    def inflated(self, holes: StationHoles) -> StationHoles:
        """A station's holes with the u the checks support."""
        return replace(
            holes,
            covariances=holes.covariances * self.rims.factor**2,
            diameter_std=holes.diameter_std * self.radii.factor,
        )

    def of(self, feature: str) -> dict[str, float | str]:
        """The u_inflation of a feature (the factor the measurement's part of its u was
        multiplied by; the calibration's share is added as it is) and the warning that says
        why; empty where no check inflated it. The residuals the checks read carry the
        calibration's own error too, so where it dominates they inflate on the safe side."""
        found = [self.radii] if feature.endswith(".diameter") else [self.rims, self.joins]
        checks = [c for c in found if c is not None]
        warnings = [w for c in checks if (w := c.warning())]
        if not warnings:
            return {}
        factor = float(np.prod([c.factor for c in checks]))
        return {"u_inflation": factor, "warning": "; ".join(warnings)}


def stitch_check(stitched: Stitched) -> Consistency | None:
    """The stations' joins against the covariances of the holes they share; None where no
    station was joined to another."""
    joined = [f for f in stitched.stations if f.transform is not None and not f.base]
    if not joined:
        return None
    return Consistency(JOINS, sum(f.chi2 for f in joined), sum(f.dof for f in joined))
