"""A pipeline's results as stored rows: each feature judged against the recipe's tolerance,
each vector with its covariance, and the job's verdict."""

import math
from collections.abc import Sequence

from app.db.models import FeatureResult, JobVerdict, RecipeFeature, VectorResult
from measurement.pipelines.base import MeasuredFeature, MeasuredVector
from measurement.tolerance import Tolerance, judge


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
            row.passed, row.decision = False, "not_measured"
        return row
    u = None if f.uncertainty is None or not math.isfinite(f.uncertainty) else float(f.uncertainty)
    row.measured, row.uncertainty = float(f.value), u
    if spec is not None:
        natural = f.natural_zero and spec.nominal + spec.lower_tol <= 0
        tolerance = Tolerance(spec.nominal, spec.lower_tol, spec.upper_tol, natural)
        j = judge(float(f.value), u, tolerance)
        row.deviation, row.passed, row.decision = j.deviation, j.passed, j.decision
    return row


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
