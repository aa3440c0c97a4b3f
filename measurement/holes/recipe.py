"""What a hole_array recipe names: the nominal layout, a prior per station, the datum and
the extraction's settings."""

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from annotated_types import Ge, Gt, Interval, Len

from measurement.errors import InvalidInput
from measurement.holes.extract import (
    EdgeEnhancement,
    RegionLimits,
)
from measurement.holes.report import neighbour_pairs
from measurement.holes.stitch import (
    Datum,
    Layout,
    best_fit_datum,
    hole_datum,
)
from measurement.holes.top_rim import HoleSection
from measurement.pipelines.base import (
    FeatureSpec,
)

HOLE_ID = re.compile(r"^[A-Za-z0-9]{1,16}$")


@dataclass(frozen=True)
class NominalHole:
    """A hole of the part in its CAD frame: centre (x, y, z) mm, diameter mm."""

    id: Annotated[str, Len(1, 16)]
    x: float
    y: float
    diameter: Annotated[float, Gt(0)]
    z: float = 0.0

    def __post_init__(self) -> None:
        if not HOLE_ID.match(self.id):
            raise InvalidInput(f"hole id '{self.id}': use 1-16 letters or digits")


@dataclass(frozen=True)
class StationPrior:
    """Where the part roughly lies at a station, as the reference camera sees it: the part
    origin ``origin_mm`` (X to image right, Y to image up, mm on the part's plane) from the
    point below the image centre, and the part's X axis turned ``turn_deg`` from image right
    towards image up. A third of the smallest hole spacing off is still identified."""

    station: Annotated[int, Ge(0)]
    origin_mm: tuple[float, float]
    turn_deg: float = 0.0


@dataclass(frozen=True)
class HoleArrayParams:
    """Recipe parameters.

    holes: the nominal layout (ids name the features: hole_<id>.position, .x, .y, .z,
    .diameter; pitch_<a>_<b>; flatness). stations: a prior per station index (frames with
    no station belong to station 0). datum: "best_fit" (least-squares fit of the measured
    holes onto the layout) or "holes" (3-2-1: the plane of the centres, datum_holes =
    (origin hole, direction hole)). pitches: the hole pairs to report, None for the
    layout's neighbours. roles: the two cameras (the first is the rig's reference).
    distance_mm: the range of distances of the holes from the reference camera (matching
    and default region limits). max_epipolar_px: matching tolerance on the epipolar line.
    region_limits: stage 4's limits, None to derive them from the diameters and distances.
    icp_distance_mm: refine each station's stitching by ICP within this pairing distance;
    None: no ICP. stage_images: return each station's stage windows as overlays.
    thickness_mm, chamfer_mm: the plate's thickness and the 45 degree chamfer at each hole's
    top rim (that wide and deep): inside each hole the cameras see the chamfer and, on the
    far side, the bore's wall; with these the edges are fitted at the top rim, where the hole
    meets the top surface (measurement.holes.top_rim). Both 0: a thin sheet.
    """

    holes: Annotated[tuple[NominalHole, ...], Len(1, 500)]
    stations: Annotated[tuple[StationPrior, ...], Len(1, 64)]
    datum: Literal["best_fit", "holes"] = "best_fit"
    datum_holes: tuple[str, str] | None = None
    pitches: tuple[tuple[str, str], ...] | None = None
    roles: tuple[str, str] = ("left", "right")
    distance_mm: tuple[Annotated[float, Gt(0)], Annotated[float, Gt(0)]] = (100.0, 1000.0)
    max_epipolar_px: Annotated[float, Interval(gt=0, le=50)] = 2.0
    edge: EdgeEnhancement = field(default_factory=EdgeEnhancement)
    region_limits: RegionLimits | None = None
    icp_distance_mm: Annotated[float, Gt(0)] | None = None
    stage_images: bool = True
    thickness_mm: Annotated[float, Interval(ge=0, le=100)] = 0.0
    chamfer_mm: Annotated[float, Interval(ge=0, le=10)] = 0.0

    def __post_init__(self) -> None:
        ids = [h.id for h in self.holes]
        if len(set(ids)) != len(ids):
            raise InvalidInput("hole ids must be unique")
        if len({s.station for s in self.stations}) != len(self.stations):
            raise InvalidInput("each station needs exactly one prior")
        if self.datum == "holes":
            if self.datum_holes is None or not set(self.datum_holes) <= set(ids):
                raise InvalidInput("datum 'holes' needs datum_holes: two ids of the layout")
            if self.datum_holes[0] == self.datum_holes[1]:
                raise InvalidInput("the two datum holes must differ")
        for a, b in self.pitches or ():
            if a not in ids or b not in ids or a == b:
                raise InvalidInput(f"pitch ({a}, {b}) must name two different holes")
        if not self.distance_mm[0] < self.distance_mm[1]:
            raise InvalidInput("distance_mm: the nearest must be below the farthest")
        if self.roles[0] == self.roles[1]:
            raise InvalidInput("roles must name two different cameras")
        if self.chamfer_mm >= min(h.diameter for h in self.holes) / 2:
            raise InvalidInput("chamfer_mm must be below the smallest hole's radius")
        if self.chamfer_mm > self.thickness_mm:
            raise InvalidInput("chamfer_mm cannot exceed thickness_mm (a chamfer is cut into it)")

    @property
    def section(self) -> HoleSection:
        return HoleSection(self.thickness_mm, self.chamfer_mm)

    def layout(self) -> Layout:
        return Layout(
            tuple(h.id for h in self.holes),
            np.array([[h.x, h.y, h.z] for h in self.holes], dtype=np.float64),
            np.array([h.diameter for h in self.holes], dtype=np.float64),
        )

    def part_datum(self, ids: Sequence[str]) -> Datum:
        """The part frame set from the measured holes ``ids`` by the recipe's datum."""
        if self.datum == "best_fit":
            return best_fit_datum(self.layout(), ids)
        assert self.datum_holes is not None  # the validator requires them
        return hole_datum(self.layout(), ids, *self.datum_holes)

    def pitch_pairs(self) -> tuple[tuple[str, str], ...]:
        return self.pitches if self.pitches is not None else neighbour_pairs(self.layout())


def features_of(params: HoleArrayParams) -> Mapping[str, FeatureSpec]:
    out = {}
    for h in params.holes:
        out[f"hole_{h.id}.position"] = FeatureSpec(
            "mm",
            f"true position of hole {h.id} (2 x radial XY deviation from nominal)",
            natural_zero=True,
        )
        for axis in "xyz":
            out[f"hole_{h.id}.{axis}"] = FeatureSpec("mm", f"hole {h.id} centre {axis}, part frame")
        out[f"hole_{h.id}.diameter"] = FeatureSpec("mm", f"diameter of hole {h.id}")
    for a, b in params.pitch_pairs():
        out[f"pitch_{a}_{b}"] = FeatureSpec("mm", f"distance between holes {a} and {b}")
    out["flatness"] = FeatureSpec(
        "mm", "peak-to-valley of the hole centres about their plane", natural_zero=True
    )
    for s in params.stations:
        out[f"station_{s.station}.holes"] = FeatureSpec(
            "count", f"holes station {s.station} contributed (0: the station failed)"
        )
    return out
