"""Route dependencies: the process context and a read session."""

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.context import Context
from app.worker.supervisor import Supervisor


def get_ctx(request: Request) -> Context:
    return request.app.state.ctx


def get_supervisor(request: Request) -> Supervisor | None:
    return request.app.state.supervisor


def get_session(ctx: Annotated[Context, Depends(get_ctx)]) -> Iterator[Session]:
    with ctx.db.session() as session:
        yield session


CtxDep = Annotated[Context, Depends(get_ctx)]
SessionDep = Annotated[Session, Depends(get_session)]
SupervisorDep = Annotated[Supervisor | None, Depends(get_supervisor)]
