"""What a planar_gauge recipe names: measuring regions on the plane and the dimensions
measured from their edges."""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

import numpy as np
from annotated_types import Ge, Gt, Interval, Len

from measurement.errors import InvalidInput
from measurement.gauging import FORM_KINDS, DimensionKind, check_dimension
from measurement.pipelines.base import FeatureSpec


@dataclass(frozen=True)
class RectangleRegion:
    """A rectangle on the plane at part height (mm, reference-plane frame): ``size_mm``
    (length along ``angle_deg``, width across) about ``centre_mm``. The one straight edge
    crossing it is fitted with a line, oriented along ``angle_deg``."""

    name: Annotated[str, Len(1, 64)]
    centre_mm: tuple[float, float]
    size_mm: tuple[Annotated[float, Gt(0)], Annotated[float, Gt(0)]]
    angle_deg: float = 0.0
    shape: Literal["rectangle"] = "rectangle"

    edge_shape: ClassVar[Literal["line"]] = "line"

    @property
    def axis(self) -> np.ndarray:
        a = np.deg2rad(self.angle_deg)
        return np.array([np.cos(a), np.sin(a)])

    @property
    def across(self) -> np.ndarray:
        return np.array([-self.axis[1], self.axis[0]])

    def contains(self, points_mm: np.ndarray) -> np.ndarray:
        """(N,) bool: which plane points (N, 2) lie inside."""
        d = points_mm - np.asarray(self.centre_mm)
        length, width = self.size_mm
        return (np.abs(d @ self.axis) <= length / 2) & (np.abs(d @ self.across) <= width / 2)

    def outline(self) -> np.ndarray:
        """(5, 2) mm polygon (closed by repetition) for drawing."""
        length, width = self.size_mm
        corners = [
            (sx * length / 2) * self.axis + (sy * width / 2) * self.across
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))
        ]
        return np.asarray(self.centre_mm) + np.array(corners)


@dataclass(frozen=True)
class AnnulusRegion:
    """The ring ``radius_mm`` +- ``band_mm`` about ``centre_mm`` on the plane at part height
    (mm, reference-plane frame); its edge is fitted with a circle."""

    name: Annotated[str, Len(1, 64)]
    centre_mm: tuple[float, float]
    radius_mm: Annotated[float, Gt(0)]
    band_mm: Annotated[float, Gt(0)]
    shape: Literal["annulus"] = "annulus"

    edge_shape: ClassVar[Literal["circle"]] = "circle"

    def __post_init__(self) -> None:
        if self.band_mm >= self.radius_mm:
            raise InvalidInput(f"annulus region '{self.name}': band_mm must be below radius_mm")

    def contains(self, points_mm: np.ndarray) -> np.ndarray:
        """(N,) bool: which plane points (N, 2) lie inside."""
        d = points_mm - np.asarray(self.centre_mm)
        return np.abs(np.hypot(d[:, 0], d[:, 1]) - self.radius_mm) <= self.band_mm

    def outline(self) -> np.ndarray:
        """(K, 2) mm outer then inner circle, for drawing."""
        t = np.linspace(0, 2 * np.pi, 181)
        ring = np.column_stack([np.cos(t), np.sin(t)])
        c, outer, inner = (
            np.asarray(self.centre_mm),
            self.radius_mm + self.band_mm,
            self.radius_mm - self.band_mm,
        )
        return np.vstack([c + outer * ring, c + inner * ring[::-1]])


# Told apart by ``shape`` ("rectangle" or "annulus"), which each recipe region states.
Region = RectangleRegion | AnnulusRegion


@dataclass(frozen=True)
class Measurement:
    """One dimension to report: stored as feature ``feature``, of ``kind``, from the edges of
    the named regions (distance: two regions; angle: two rectangles; straightness: one
    rectangle; diameter, radius, centre_x, centre_y, roundness: one annulus)."""

    feature: Annotated[str, Len(1, 64)]
    kind: DimensionKind
    regions: tuple[str, ...]

    @property
    def unit(self) -> str:
        return "deg" if self.kind == "angle" else "mm"


@dataclass(frozen=True)
class PlanarGaugeParams:
    """Recipe parameters.

    part_height_mm: height of the measured edges above the reference plane (the paper's
    dz - dh once the target thickness is in the calibration), with its standard uncertainty.
    prefilter_sigma_px: Gaussian pre-filter for the pixel contours and their normals; the
    subpixel fit uses the stacked, unfiltered frames (the logistic fit is already at the
    noise bound, and filtering would shift curved edges). roundness_cutoff_upr,
    straightness_cutoff_mm: the Gaussian profile filters form is evaluated through
    (ISO 12181-2: undulations per revolution; ISO 12780-2: cut-off wavelength).
    """

    regions: Annotated[tuple[Region, ...], Len(1, 64)]
    measurements: Annotated[tuple[Measurement, ...], Len(1, 64)]
    part_height_mm: Annotated[float, Ge(0)] = 0.0
    part_height_uncertainty_mm: Annotated[float, Ge(0)] = 0.0
    prefilter_sigma_px: Annotated[float, Interval(ge=0, le=5)] = 1.0
    profile_half_length_px: Annotated[int, Interval(ge=4, le=30)] = 8
    roundness_cutoff_upr: Annotated[int, Interval(ge=5, le=1500)] = 50
    straightness_cutoff_mm: Annotated[float, Interval(gt=0, le=100)] = 2.5

    def __post_init__(self) -> None:
        by_name = {r.name: r for r in self.regions}
        if len(by_name) != len(self.regions):
            raise InvalidInput("region names must be unique")
        if len({m.feature for m in self.measurements}) != len(self.measurements):
            raise InvalidInput("measurement feature names must be unique")
        for m in self.measurements:
            unknown = [r for r in m.regions if r not in by_name]
            if unknown:
                raise InvalidInput(f"measurement '{m.feature}' names unknown regions {unknown}")
            check_dimension(m.kind, [by_name[r].edge_shape for r in m.regions])


def features_of(params: PlanarGaugeParams) -> Mapping[str, FeatureSpec]:
    return {
        m.feature: FeatureSpec(
            m.unit, f"{m.kind} of {' and '.join(m.regions)}", natural_zero=m.kind in FORM_KINDS
        )
        for m in params.measurements
    }
