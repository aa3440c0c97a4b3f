from fastapi import APIRouter, status
from sqlalchemy.orm import Session

from app.api.deps import CtxDep, SessionDep
from app.api.schemas import RigIn, RigOut
from app.services import rigs

router = APIRouter(prefix="/rigs", tags=["rigs"])


@router.post("", status_code=status.HTTP_201_CREATED)
def create_rig(body: RigIn, ctx: CtxDep) -> RigOut:
    """A rig with 1, 2 or N cameras, each named by its role (c1, left/right, c1..cN)."""

    def work(s: Session) -> RigOut:
        rig = rigs.create_rig(
            s,
            name=body.name,
            description=body.description,
            cameras=[c.model_dump() for c in body.cameras],
        )
        return RigOut.model_validate(rig)

    return ctx.db.retrying(work)


@router.get("")
def list_rigs(session: SessionDep) -> list[RigOut]:
    return [RigOut.model_validate(r) for r in rigs.list_rigs(session)]


@router.get("/{rig_id}")
def get_rig(rig_id: int, session: SessionDep) -> RigOut:
    return RigOut.model_validate(rigs.get_rig(session, rig_id))
