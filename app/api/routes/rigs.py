from fastapi import APIRouter, status
from sqlalchemy.orm import Session

from app.api.deps import CtxDep, SessionDep
from app.api.routes.retirement import add_retirement_routes
from app.api.schemas import (
    CalibrationCheckOut,
    CalibrationHistoryEntry,
    CalibrationHistoryOut,
    RigHealthOut,
    RigIn,
    RigOut,
)
from app.db.models import utcnow
from app.services import calibration_checks, rigs
from app.services.calibrations import list_calibrations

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
def list_rigs(session: SessionDep, include_retired: bool = False) -> list[RigOut]:
    return [RigOut.model_validate(r) for r in rigs.list_rigs(session, include_retired)]


@router.get("/calibration-health")
def calibration_health(ctx: CtxDep, session: SessionDep) -> list[RigHealthOut]:
    """Each rig's calibration state: drifting or watch by its active calibration's latest
    drift check, stale when neither that calibration nor a stable check of it is younger
    than ``calibration_max_age_days``, uncalibrated without an active one."""
    return [
        RigHealthOut.model_validate(calibration_checks.rig_health(session, r, ctx.settings))
        for r in rigs.list_rigs(session)
    ]


@router.get("/{rig_id}/calibration-history")
def calibration_history(rig_id: int, ctx: CtxDep, session: SessionDep) -> CalibrationHistoryOut:
    """The rig's calibrations, oldest first, each with its age, verdict and drift checks,
    and the rig's state with the limits that decide it."""
    rig = rigs.get_rig(session, rig_id)
    cals = list_calibrations(session, rig_id, include_retired=True)
    checks = calibration_checks.checks_of(session, [c.id for c in cals])
    now = utcnow()
    return CalibrationHistoryOut(
        rig_id=rig.id,
        alarm_px=ctx.settings.drift_alarm_px,
        max_age_days=ctx.settings.calibration_max_age_days,
        health=RigHealthOut.model_validate(
            calibration_checks.rig_health(session, rig, ctx.settings, now)
        ),
        calibrations=[
            CalibrationHistoryEntry(
                id=c.id,
                name=c.name,
                mode=c.mode,
                status=c.status,
                verdict=c.verdict,
                is_active=c.is_active,
                created_at=c.created_at,
                activated_at=c.activated_at,
                age_days=(now - c.created_at).total_seconds() / 86400,
                checks=[CalibrationCheckOut.model_validate(k) for k in checks[c.id]],
            )
            for c in cals
        ],
    )


@router.get("/{rig_id}")
def get_rig(rig_id: int, session: SessionDep) -> RigOut:
    return RigOut.model_validate(rigs.get_rig(session, rig_id))


add_retirement_routes(
    router, "", "rig_id", "rig", rigs.get_rig, lambda _, r: RigOut.model_validate(r), RigOut
)
