"""The retire, restore and delete endpoints that recipes, rigs and calibrations share."""

import inspect
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Response, status
from sqlalchemy.orm import Session

from app.api.deps import CtxDep
from app.services.retirement import T, delete_unused, restore, retire


def _named_id(handler: Callable[..., Any], id_name: str) -> Callable[..., Any]:
    """The handler as FastAPI sees it: the item's id named as the resource's other routes name
    it (rig_id, recipe_id...), so that the docs show one path per resource."""
    sig = inspect.signature(handler)
    item = inspect.Parameter(id_name, inspect.Parameter.KEYWORD_ONLY, annotation=int)
    kept = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    handler.__signature__ = sig.replace(parameters=[item, *kept])  # type: ignore[attr-defined]
    return handler


def add_retirement_routes(
    router: APIRouter,
    path: str,
    id_name: str,
    what: str,
    load: Callable[[Session, int], T],
    show: Callable[[Session, T], Any],
    response_model: type,
) -> None:
    """POST {path}/{id}/retire and /restore, DELETE {path}/{id}, for ``what`` (a noun)."""

    def changed_by(change: Callable[[Session, T], T]) -> Callable[..., Any]:
        def handler(*, ctx: CtxDep, **item: int) -> Any:
            with ctx.db.transaction() as s:
                return show(s, change(s, load(s, item[id_name])))

        return _named_id(handler, id_name)

    def delete_item(*, ctx: CtxDep, **item: int) -> Response:
        with ctx.db.transaction() as s:
            delete_unused(s, load(s, item[id_name]))
        return Response(status_code=status.HTTP_204_NO_CONTENT)

    for action, change, summary, description in (
        (
            "retire",
            retire,
            f"Retire a {what}",
            "Hidden from the lists (``?include_retired=true`` shows it), refused for new work, "
            "kept with the jobs that refer to it.",
        ),
        (
            "restore",
            restore,
            f"Restore a retired {what}",
            "Usable again; a calibration is not made its rig's active one again (activate it).",
        ),
    ):
        router.add_api_route(
            f"{path}/{{{id_name}}}/{action}",
            changed_by(change),
            name=f"{action}_item",
            methods=["POST"],
            response_model=response_model,
            summary=summary,
            description=description,
        )
    router.add_api_route(
        f"{path}/{{{id_name}}}",
        _named_id(delete_item, id_name),
        methods=["DELETE"],
        status_code=status.HTTP_204_NO_CONTENT,
        summary=f"Delete a {what} no job refers to",
        description="409 (code ``in_use``) where a job refers to it: retire it instead.",
        responses={409: {"description": "A job refers to it"}},
    )
