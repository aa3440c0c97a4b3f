"""Retiring and deleting recipes, rigs and calibrations. What a job refers to is retired:
hidden from the lists, refused for new work, kept (with its jobs) for the history. What
nothing refers to may be deleted."""

from typing import TypeVar

from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db.models import CalibrationCheck, CalibrationSession, Job, Recipe, Rig, utcnow
from app.errors import Conflict, Unprocessable

Retirable = Recipe | Rig | CalibrationSession
T = TypeVar("T", Recipe, Rig, CalibrationSession)


def _kind(item: Retirable) -> str:
    return {Recipe: "recipe", Rig: "rig", CalibrationSession: "calibration"}[type(item)]


def _jobs_using(session: Session, item: Retirable) -> int:
    """Measurement jobs that refer to the item (a calibration's own calibration runs do not
    count: they go with it)."""
    q = select(func.count()).select_from(Job)
    if isinstance(item, Recipe):
        q = q.where(Job.recipe_id == item.id)
    elif isinstance(item, Rig):
        q = q.where(Job.rig_id == item.id)
    else:
        q = q.where(Job.calibration_id == item.id, Job.kind == "measurement")
    return int(session.scalar(q) or 0)


def retire(session: Session, item: T) -> T:
    """Hidden and refused for new work from now on; a retired calibration is no longer its
    rig's active one."""
    if item.retired_at is None:
        item.retired_at = utcnow()
    if isinstance(item, CalibrationSession):
        item.is_active = False
    session.flush()
    return item


def restore(session: Session, item: T) -> T:
    """Usable again (a calibration is not made active again: activate it)."""
    item.retired_at = None
    session.flush()
    return item


def delete_unused(session: Session, item: Retirable) -> None:
    """Delete the item; Conflict (409) where a job refers to it (retire it instead)."""
    kind = _kind(item)
    used = _jobs_using(session, item)
    if used:
        raise Conflict(
            f"{kind} {item.id} is used by {used} job(s): retire it instead (POST "
            f"/api/v1/{kind}s/{item.id}/retire), which hides it and keeps it for their history",
            "in_use",
        )
    if isinstance(item, Rig):
        held = session.scalar(
            select(func.count())
            .select_from(CalibrationSession)
            .where(CalibrationSession.rig_id == item.id)
        )
        if held:
            raise Conflict(
                f"rig {item.id} holds {held} calibration(s): delete or retire them first",
                "in_use",
            )
    if isinstance(item, CalibrationSession):
        _check_calibration_can_go(session, item)
        # its own runs go with it; a measurement job that came in meanwhile stops the delete
        session.execute(delete(Job).where(Job.calibration_id == item.id, Job.kind == "calibration"))
    session.delete(item)
    try:
        session.flush()
    except IntegrityError as exc:  # a job referring to it came in meanwhile
        raise Conflict(f"{kind} {item.id} is in use now: retire it instead", "in_use") from exc


def _check_calibration_can_go(session: Session, cal: CalibrationSession) -> None:
    """Conflict for the rig's active calibration, one being computed, and one whose drift
    checks are the rig's history (retire those)."""
    why = None
    if cal.is_active:
        why = "it is its rig's active calibration (activate another first)"
    elif cal.status in ("queued", "running"):
        why = f"it is {cal.status} (wait for its run to end)"
    elif session.scalar(
        select(func.count())
        .select_from(CalibrationCheck)
        .where(CalibrationCheck.calibration_id == cal.id)
    ):
        why = "its drift checks are part of the rig's history: retire it instead"
    if why is not None:
        raise Conflict(f"calibration {cal.id} cannot be deleted: {why}", "in_use")


def refuse_retired(item: Retirable) -> None:
    """Unprocessable (422) for new work on a retired item."""
    if item.retired_at is not None:
        kind = _kind(item)
        raise Unprocessable(
            f"{kind} {item.id} was retired on {item.retired_at:%Y-%m-%d}: restore it (POST "
            f"/api/v1/{kind}s/{item.id}/restore) or choose another",
            f"{kind}_retired",
        )
