"""Stored jobs as API bodies: the one place a Job row becomes JobOut or JobDetailOut."""

import numpy as np

from app.api.schemas import ArtifactOut, JobDetailOut, JobOut, VectorResultOut
from app.db.models import Job, VectorResult
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import ResultSection


def job_out(job: Job) -> JobOut:
    return JobOut(**_job_fields(job))


def _job_fields(job: Job) -> dict[str, object]:
    fields = {
        name: getattr(job, name)
        for name in JobOut.model_fields
        if name not in ("recipe_name", "recipe_version", "pipeline")
    }
    if job.recipe is None:  # a calibration job
        return fields | {"recipe_name": None, "recipe_version": None, "pipeline": None}
    return fields | {
        "recipe_name": job.recipe.name,
        "recipe_version": job.recipe.version,
        "pipeline": job.recipe.pipeline,
    }


def vector_out(v: VectorResult) -> VectorResultOut:
    """Radians become degrees here, at the API edge (docs/conventions.md), covariance too."""
    scale = np.array([np.rad2deg(1.0) if u == "rad" else 1.0 for u in v.units])
    units = ["deg" if u == "rad" else u for u in v.units]
    cov = None if v.covariance is None else np.asarray(v.covariance) * np.outer(scale, scale)
    return VectorResultOut(
        name=v.name,
        frame=v.frame,
        components=v.components,
        units=units,
        values=(np.asarray(v.values) * scale).tolist(),
        uncertainties=None if cov is None else np.sqrt(np.clip(np.diag(cov), 0, None)).tolist(),
        covariance=None if cov is None else cov.tolist(),
    )


def _sections(job: Job) -> list[ResultSection]:
    if job.recipe is None:
        return []
    try:
        return list(get_pipeline(job.recipe.pipeline).sections)
    except ValueError:  # a pipeline no longer installed: its results still show as features
        return []


def job_detail(job: Job) -> JobDetailOut:
    artifacts = [
        ArtifactOut.model_validate(a).model_copy(
            update={"url": f"/api/v1/jobs/{job.id}/artifacts/{a.id}"}
        )
        for a in job.artifacts
    ]
    return JobDetailOut(
        **_job_fields(job),
        inputs=job.inputs,
        results=job.results,
        vectors=[vector_out(v) for v in job.vectors],
        artifacts=artifacts,
        sections=_sections(job),
        stage_ms=job.stage_ms,
        webhook_url=job.webhook_url,
        webhook_status=job.webhook_status,
    )
