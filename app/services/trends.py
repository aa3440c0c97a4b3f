"""Run charts: one feature of one recipe (all versions) over finished jobs, with the process
capability of the values in the window."""

import math
import statistics
from dataclasses import dataclass
from datetime import datetime
from typing import Annotated

from pydantic import Field
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import FeatureResult, Job, Recipe


@dataclass(frozen=True)
class TrendPoint:
    job_id: int
    part_serial: str | None
    created_at: datetime
    recipe_version: int
    measured: float | None
    uncertainty: float | None
    nominal: float | None
    lower_tol: float | None
    upper_tol: float | None
    passed: bool | None


@dataclass(frozen=True)
class Capability:
    """Over the measured values: mean, sample sigma, and Cp / Cpk against the limits of the
    newest point (LSL = nominal + lower_tol, USL = nominal + upper_tol); None where undefined
    (a one-sided tolerance has one limit, its Cpk that limit's index and no Cp)
    (fewer than 2 values, no spread, no tolerance)."""

    n: Annotated[int, Field(description="values in the window (measured)")]
    not_measured: int
    mean: float | None
    sigma: Annotated[float | None, Field(description="sample standard deviation")]
    lsl: Annotated[float | None, Field(description="nominal + lower_tol of the newest point")]
    usl: Annotated[float | None, Field(description="nominal + upper_tol of the newest point")]
    cp: Annotated[float | None, Field(description="(USL - LSL) / 6 sigma")]
    cpk: Annotated[float | None, Field(description="min(USL - mean, mean - LSL) / 3 sigma")]


def trend(
    session: Session,
    *,
    recipe: str,
    feature: str,
    limit: int,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
) -> tuple[str | None, list[TrendPoint]]:
    """(unit, points oldest first): the newest ``limit`` succeeded jobs in the window."""
    q = (
        select(FeatureResult, Job, Recipe.version)
        .join(Job, FeatureResult.job_id == Job.id)
        .join(Recipe, Job.recipe_id == Recipe.id)
        .where(Recipe.name == recipe, FeatureResult.name == feature, Job.status == "succeeded")
        .order_by(Job.created_at.desc(), Job.id.desc())
        .limit(limit)
    )
    if created_after is not None:
        q = q.where(Job.created_at >= created_after)
    if created_before is not None:
        q = q.where(Job.created_at < created_before)
    rows = list(session.execute(q))[::-1]
    points = [
        TrendPoint(
            job.id,
            job.part_serial,
            job.created_at,
            version,
            r.measured,
            r.uncertainty,
            r.nominal,
            r.lower_tol,
            r.upper_tol,
            r.passed,
        )
        for r, job, version in rows
    ]
    return (rows[-1][0].unit if rows else None), points


def capability(points: list[TrendPoint]) -> Capability:
    values = [p.measured for p in points if p.measured is not None]
    n = len(values)
    mean = statistics.fmean(values) if values else None
    sigma = statistics.stdev(values) if n >= 2 else None
    last = points[-1] if points else None
    lsl = usl = None
    if last is not None and last.nominal is not None:
        lsl = None if last.lower_tol is None else last.nominal + last.lower_tol
        usl = None if last.upper_tol is None else last.nominal + last.upper_tol
    cp = cpk = None
    if sigma and mean is not None:
        # one-sided (ISO 22514-2): Cpk is the one limit's index, Cp is undefined
        margins = [usl - mean] if usl is not None else []
        margins += [mean - lsl] if lsl is not None else []
        cpk = min(margins) / (3 * sigma) if margins else None
        if lsl is not None and usl is not None:
            cp = (usl - lsl) / (6 * sigma)
    finite = [v if v is None or math.isfinite(v) else None for v in (cp, cpk)]
    return Capability(n, len(points) - n, mean, sigma, lsl, usl, *finite)
