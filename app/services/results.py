"""A pipeline's results as stored rows: each feature judged against the recipe's tolerance,
each vector with its covariance, and the job's verdict and decision."""

import math
from collections.abc import Sequence

from app.db.models import FeatureResult, JobVerdict, RecipeFeature, VectorResult
from measurement.pipelines.base import MeasuredFeature, MeasuredVector
from measurement.tolerance import JobDecision, Tolerance, job_decision, judge, uncertainty_ratio


def _json_safe(value: float | str) -> float | str:
    if isinstance(value, str):
        return value
    v = float(value)
    return v if math.isfinite(v) else str(v)


def feature_row(f: MeasuredFeature, spec: RecipeFeature | None) -> FeatureResult:
    """A stored result: the measured value judged against the recipe's tolerance, if any.
    A feature the pipeline could not measure is stored without a value and fails its
    tolerance."""
    details = {k: _json_safe(v) for k, v in f.details.items()}
    row = FeatureResult(name=f.name, unit=f.unit, details=details)
    if spec is not None:
        row.nominal, row.lower_tol, row.upper_tol = spec.nominal, spec.lower_tol, spec.upper_tol
    if f.value is None:
        row.measured, row.not_measured = None, f.not_measured
        if spec is not None:
            row.lower_tol = feature_tolerance(spec, f.natural_zero).lower
            row.passed, row.decision = False, "not_measured"
        return row
    u = None if f.uncertainty is None or not math.isfinite(f.uncertainty) else float(f.uncertainty)
    row.measured, row.uncertainty = float(f.value), u
    if spec is not None:
        tolerance = feature_tolerance(spec, f.natural_zero)
        row.lower_tol = tolerance.lower
        j = judge(float(f.value), u, tolerance)
        row.deviation, row.passed, row.decision = j.deviation, j.passed, j.decision
        row.uncertainty_ratio = uncertainty_ratio(u, tolerance)
    return row


def feature_tolerance(spec: RecipeFeature, natural_zero: bool) -> Tolerance:
    """The recipe's tolerance; for a form or position error (zero at best) a lower limit at or
    below zero is its natural bound, no limit (recipes written before one-sided limits)."""
    lower = spec.lower_tol
    if natural_zero and lower is not None and spec.nominal + lower <= 0:
        lower = None
    return Tolerance(spec.nominal, lower, spec.upper_tol, 0.0 if natural_zero else None)


def vector_row(v: MeasuredVector) -> VectorResult:
    return VectorResult(
        name=v.name,
        frame=v.frame,
        components=list(v.components),
        units=list(v.units),
        values=[float(x) for x in v.values],
        covariance=None if v.covariance is None else v.covariance.tolist(),
    )


def verdict(rows: Sequence[FeatureResult]) -> JobVerdict | None:
    """pass when every toleranced feature passed, fail when one did; None: none toleranced."""
    toleranced = [r.passed for r in rows if r.passed is not None]
    return None if not toleranced else ("pass" if all(toleranced) else "fail")


def decision(rows: Sequence[FeatureResult]) -> JobDecision | None:
    return job_decision(r.decision for r in rows)
