"""Rigs and their cameras."""

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app.db.models import Camera, Rig
from app.errors import Conflict, NotFound


def create_rig(
    session: Session, *, name: str, description: str, cameras: list[dict[str, object]]
) -> Rig:
    if session.scalar(select(Rig.id).where(Rig.name == name)) is not None:
        raise Conflict(f"a rig named '{name}' already exists", "rig_exists")
    rig = Rig(name=name, description=description, cameras=[Camera(**c) for c in cameras])
    session.add(rig)
    session.flush()
    return rig


def get_rig(session: Session, rig_id: int) -> Rig:
    rig = session.get(Rig, rig_id, options=[selectinload(Rig.cameras)])
    if rig is None:
        raise NotFound(f"rig {rig_id} does not exist", "rig_not_found")
    return rig


def list_rigs(session: Session, include_retired: bool = False) -> list[Rig]:
    q = select(Rig).options(selectinload(Rig.cameras)).order_by(Rig.id)
    if not include_retired:
        q = q.where(Rig.retired_at.is_(None))
    return list(session.scalars(q))
