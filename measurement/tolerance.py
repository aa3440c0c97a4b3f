"""Conformance decisions for a measured value against a tolerance (ISO 14253-1 style)."""

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from measurement.errors import InvalidInput

Decision = Literal["conforms", "does_not_conform", "not_proven"]
# A job's decision from its features': any out of tolerance decides it, then any not measured
# (the part was not wholly inspected), then any not proven.
JobDecision = Literal["conforms", "does_not_conform", "not_proven", "incomplete"]


@dataclass(frozen=True)
class Tolerance:
    """Nominal value with lower and upper deviation limits, same unit; None: no limit on that
    side (a one-sided specification, ISO 14253-1).

    natural_bound: the value the characteristic cannot go below (0 for a form or position
    error). It is no specification limit, and no decision looks at it; it bounds the span
    that the tolerance-to-uncertainty ratio is taken over.
    """

    nominal: float
    lower: float | None
    upper: float | None
    natural_bound: float | None = None

    def __post_init__(self) -> None:
        if self.lower is None and self.upper is None:
            raise InvalidInput("a tolerance needs a lower limit, an upper limit or both")
        if self.lower is not None and self.upper is not None and not self.lower <= self.upper:
            raise InvalidInput(f"tolerance lower {self.lower} exceeds upper {self.upper}")

    @property
    def span(self) -> float | None:
        """The tolerance interval's width T; for an upper limit over a natural bound, from the
        bound to the limit (VDA 5); None where one side is open."""
        if self.lower is not None and self.upper is not None:
            return self.upper - self.lower
        if self.upper is not None and self.natural_bound is not None:
            return self.nominal + self.upper - self.natural_bound
        return None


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
    lower = -math.inf if tol.lower is None else tol.lower
    upper = math.inf if tol.upper is None else tol.upper
    passed = lower <= dev <= upper
    U = 0.0 if uncertainty is None else k * uncertainty
    if lower <= dev - U and dev + U <= upper:
        decision: Decision = "conforms"
    elif dev + U < lower or dev - U > upper:
        decision = "does_not_conform"
    else:
        decision = "not_proven"
    return Judgement(deviation=dev, passed=passed, decision=decision)


def uncertainty_ratio(uncertainty: float | None, tol: Tolerance, k: float = 2.0) -> float | None:
    """2U / T: the share of the tolerance that the expanded uncertainty interval takes (VDA 5's
    capability ratio; a measurement process is capable at 0.3 or less). None where the
    tolerance has no finite span or the value has no uncertainty."""
    span = tol.span
    if uncertainty is None or span is None or span <= 0:
        return None
    return 2 * k * uncertainty / span


def job_decision(decisions: Iterable[str | None]) -> JobDecision | None:
    """The job's decision from its toleranced features' (None entries: no tolerance)."""
    given = {d for d in decisions if d is not None}
    if not given:
        return None
    if "does_not_conform" in given:
        return "does_not_conform"
    if "not_measured" in given:
        return "incomplete"
    return "not_proven" if "not_proven" in given else "conforms"
