"""The retire, restore and delete endpoints that recipes, rigs and calibrations share."""

from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Response, status
from sqlalchemy.orm import Session

from app.api.deps import CtxDep
from app.services.retirement import T, delete_unused, restore, retire


def add_retirement_routes(
    router: APIRouter,
    path: str,
    what: str,
    load: Callable[[Session, int], T],
    show: Callable[[Session, T], Any],
    response_model: type,
) -> None:
    """POST {path}/{id}/retire and /restore, DELETE {path}/{id}, for ``what`` (a noun)."""

    def retire_item(item_id: int, ctx: CtxDep) -> Any:
        with ctx.db.transaction() as s:
            return show(s, retire(s, load(s, item_id)))

    def restore_item(item_id: int, ctx: CtxDep) -> Any:
        with ctx.db.transaction() as s:
            return show(s, restore(s, load(s, item_id)))

    def delete_item(item_id: int, ctx: CtxDep) -> Response:
        with ctx.db.transaction() as s:
            delete_unused(s, load(s, item_id))
        return Response(status_code=status.HTTP_204_NO_CONTENT)

    router.add_api_route(
        f"{path}/{{item_id}}/retire",
        retire_item,
        methods=["POST"],
        response_model=response_model,
        summary=f"Retire a {what}",
        description="Hidden from the lists (``?include_retired=true`` shows it), refused for "
        "new work, kept with the jobs that refer to it.",
    )
    router.add_api_route(
        f"{path}/{{item_id}}/restore",
        restore_item,
        methods=["POST"],
        response_model=response_model,
        summary=f"Restore a retired {what}",
        description="Usable again; a calibration is not made its rig's active one again "
        "(activate it).",
    )
    router.add_api_route(
        f"{path}/{{item_id}}",
        delete_item,
        methods=["DELETE"],
        status_code=status.HTTP_204_NO_CONTENT,
        summary=f"Delete a {what} no job refers to",
        description="409 (code ``in_use``) where a job refers to it: retire it instead.",
        responses={409: {"description": "A job refers to it"}},
    )
