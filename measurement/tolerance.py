"""Conformance decisions for a measured value against a tolerance (ISO 14253-1 style)."""

from dataclasses import dataclass
from typing import Literal

import numpy as np

from measurement.errors import InvalidInput

Decision = Literal["conforms", "does_not_conform", "not_proven"]


@dataclass(frozen=True)
class Tolerance:
    """Nominal value with lower and upper deviation limits (lower <= 0 <= upper), same unit.

    natural_lower: the characteristic cannot go below nominal + lower (a form or position
    error, zero at best): that bound is no specification limit, and decisions look at the
    upper limit alone (a one-sided specification, ISO 14253-1).
    """

    nominal: float
    lower: float
    upper: float
    natural_lower: bool = False

    def __post_init__(self) -> None:
        if not self.lower <= self.upper:
            raise InvalidInput(f"tolerance lower {self.lower} exceeds upper {self.upper}")


@dataclass(frozen=True)
class Judgement:
    """deviation = measured - nominal; passed: the value itself lies within the limits;
    decision: whether the expanded uncertainty interval (k * u) lies wholly inside
    (conforms), wholly outside (does_not_conform) or straddles a limit (not_proven)."""

    deviation: float
    passed: bool
    decision: Decision


def judge(measured: float, uncertainty: float | None, tol: Tolerance, k: float = 2.0) -> Judgement:
    dev = measured - tol.nominal
    passed = tol.lower <= dev <= tol.upper
    U = 0.0 if uncertainty is None else k * uncertainty
    lower = -np.inf if tol.natural_lower else tol.lower
    if lower <= dev - U and dev + U <= tol.upper:
        decision: Decision = "conforms"
    elif dev + U < lower or dev - U > tol.upper:
        decision = "does_not_conform"
    else:
        decision = "not_proven"
    return Judgement(deviation=dev, passed=passed, decision=decision)
