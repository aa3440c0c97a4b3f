"""Recipes: immutable, versioned; parameters validated against the pipeline's parameter type."""

from typing import Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from app.db.models import Recipe, RecipeFeature
from app.errors import NotFound, Unprocessable
from app.services.param_errors import field_errors
from measurement.errors import InvalidInput
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import Pipeline


class InvalidParams(Unprocessable):
    """Parameter errors with the field each one belongs to."""

    def __init__(self, detail: str, fields: list[dict[str, Any]]) -> None:
        super().__init__(detail, "invalid_params")
        self.fields = fields


def pipeline_or_422(name: str) -> Pipeline:
    try:
        return get_pipeline(name)
    except InvalidInput as exc:
        raise Unprocessable(str(exc), "unknown_pipeline") from exc


def validate_params(pipeline: Pipeline, params: dict[str, Any]) -> Any:
    """Recipe parameters -> the pipeline's parameter object, or InvalidParams naming fields."""
    adapter: TypeAdapter[Any] = TypeAdapter(pipeline.params_type)
    try:
        return adapter.validate_python(params, strict=False)
    except ValidationError as exc:
        fields = field_errors(exc)
        summary = "; ".join(f"{f['field']}: {f['message']}" for f in fields)
        raise InvalidParams(f"invalid parameters for {pipeline.name}: {summary}", fields) from exc


def params_json(pipeline: Pipeline, params_obj: Any) -> dict[str, Any]:
    return TypeAdapter(pipeline.params_type).dump_python(params_obj, mode="json")


def create_recipe(
    session: Session,
    *,
    name: str,
    pipeline: str,
    params: dict[str, Any],
    features: list[dict[str, Any]],
    description: str,
) -> Recipe:
    """A new version of recipe ``name`` (version 1 if the name is new)."""
    pipe = pipeline_or_422(pipeline)
    # Store every parameter explicitly, defaults included: the job must be re-runnable as is.
    params_obj = validate_params(pipe, params)
    stored_params = params_json(pipe, params_obj)
    measured = pipe.features_of(params_obj)
    rows = []
    for i, f in enumerate(features):
        spec = measured.get(f["name"])
        if spec is None:
            raise InvalidParams(
                f"feature '{f['name']}' is not measured by {pipe.name} with these parameters "
                f"(it measures: {', '.join(measured)})",
                [{"field": f"features.{i}.name", "message": "unknown feature"}],
            )
        lower, upper = f.get("lower_tol"), f.get("upper_tol")
        if lower is not None and upper is not None and not lower <= upper:
            raise InvalidParams(
                f"feature '{f['name']}': lower_tol must not exceed upper_tol",
                [{"field": f"features.{i}.lower_tol", "message": "exceeds upper_tol"}],
            )
        if spec.natural_zero and lower is not None and f["nominal"] + lower <= 0:
            lower = None  # zero is the natural bound of a form or position error, no limit
        if lower is None and upper is None:
            raise InvalidParams(
                f"feature '{f['name']}' is a form or position error, zero at best: its "
                "tolerance needs an upper limit (a lower one at or below zero is no limit)",
                [{"field": f"features.{i}.upper_tol", "message": "an upper limit is needed"}],
            )
        rows.append(
            RecipeFeature(
                name=f["name"],
                unit=spec.unit,
                nominal=f["nominal"],
                lower_tol=lower,
                upper_tol=upper,
            )
        )
    if len({r.name for r in rows}) != len(rows):
        raise Unprocessable("a feature is listed twice", "duplicate_feature")
    latest = session.scalar(select(func.max(Recipe.version)).where(Recipe.name == name))
    recipe = Recipe(
        name=name,
        version=(latest or 0) + 1,
        description=description,
        pipeline=pipe.name,
        pipeline_version=pipe.version,
        params=stored_params,
        features=rows,
    )
    session.add(recipe)
    session.flush()
    return recipe


def get_recipe(session: Session, recipe_id: int) -> Recipe:
    recipe = session.get(Recipe, recipe_id, options=[selectinload(Recipe.features)])
    if recipe is None:
        raise NotFound(f"recipe {recipe_id} does not exist", "recipe_not_found")
    return recipe


def list_recipes(
    session: Session, name: str | None = None, include_retired: bool = False
) -> list[Recipe]:
    q = select(Recipe).options(selectinload(Recipe.features)).order_by(Recipe.name, Recipe.version)
    if not include_retired:
        q = q.where(Recipe.retired_at.is_(None))
    if name is not None:
        q = q.where(Recipe.name == name)
    return list(session.scalars(q))
