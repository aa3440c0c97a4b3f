"""Two stored calibrations compared camera by camera (measurement.calibration.compare)."""

from sqlalchemy.orm import Session

from app.errors import Conflict, Unprocessable
from app.services.calibration_codec import to_measurement
from app.services.calibrations import get_calibration
from measurement.calibration.compare import ProjectionDifference, projection_difference
from measurement.errors import InvalidInput


def compare_calibrations(
    session: Session, first_id: int, second_id: int, *, fit_rotation: bool, fit_radius: float
) -> dict[str, ProjectionDifference]:
    """The projection difference of ``second`` against ``first`` for each camera role both
    calibrate, with the same image size."""
    found = []
    for cal_id in (first_id, second_id):
        cal = get_calibration(session, cal_id)
        if cal.result is None:
            raise Conflict(
                f"calibration {cal.id} is {cal.status} and has no result to compare",
                "calibration_not_ready",
            )
        found.append(to_measurement(cal.result))
    first, second = found
    roles = [r for r in first.cameras if r in second.cameras]
    if not roles:
        raise Unprocessable(
            f"calibrations {first_id} and {second_id} have no camera role in common "
            f"({sorted(first.cameras)} and {sorted(second.cameras)})",
            "no_common_camera",
        )
    try:
        return {
            role: projection_difference(
                first.camera(role), second.camera(role), fit_rotation, fit_radius
            )
            for role in roles
        }
    except InvalidInput as exc:
        raise Unprocessable(str(exc), "not_comparable") from exc
