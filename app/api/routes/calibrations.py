from fastapi import APIRouter, status

from app.api.deps import CtxDep, SessionDep
from app.api.schemas import CalibrationImport, CalibrationOut
from app.services import calibrations

router = APIRouter(prefix="/calibrations", tags=["calibrations"])


@router.post("/import", status_code=status.HTTP_201_CREATED)
def import_calibration(body: CalibrationImport, ctx: CtxDep) -> CalibrationOut:
    """Store a calibration computed elsewhere (intrinsics per camera, reference planes)."""
    with ctx.db.transaction() as s:
        cal = calibrations.import_calibration(
            s,
            rig_id=body.rig_id,
            name=body.name,
            mode=body.mode,
            camera_model=body.camera_model,
            target=body.target.model_dump(),
            result=body.result.model_dump(),
            activate=body.activate,
        )
        return CalibrationOut.model_validate(cal)


@router.get("")
def list_calibrations(session: SessionDep, rig_id: int | None = None) -> list[CalibrationOut]:
    return [
        CalibrationOut.model_validate(c) for c in calibrations.list_calibrations(session, rig_id)
    ]


@router.get("/{calibration_id}")
def get_calibration(calibration_id: int, session: SessionDep) -> CalibrationOut:
    return CalibrationOut.model_validate(calibrations.get_calibration(session, calibration_id))


@router.post("/{calibration_id}/activate")
def activate_calibration(calibration_id: int, ctx: CtxDep) -> CalibrationOut:
    """Make this the rig's active calibration: jobs use it unless they name another."""
    with ctx.db.transaction() as s:
        return CalibrationOut.model_validate(calibrations.activate_calibration(s, calibration_id))
