"""Guided capture for a draft session: the target found in each uploaded view (once per view,
kept on the view), then measurement.calibration.guidance per camera."""

import time
from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from app.blobs import BlobStore
from app.db.models import CalibrationSession, CalibrationView
from app.images import load_pixels
from app.services.calibrations import session_targets
from app.services.rigs import get_rig
from app.services.target_check import CHECK_MAX_PIXELS, detection_slot
from app.services.uploads import get_blob
from measurement.calibration.detect import TargetRejected, detect_target
from measurement.calibration.guidance import CaptureGuide, capture_guide
from measurement.calibration.session import REFERENCE_PREFIX
from measurement.calibration.target import TargetSpec
from measurement.errors import MeasurementError

# one request detects for this long at most; the rest is left for the next (pending)
BUDGET_S = 8.0


@dataclass(frozen=True)
class CameraGuide:
    guide: CaptureGuide
    pending: int  # views not detected yet (the next request goes on)
    not_found: dict[str, str]  # view file name -> why the target was not found


def _detect(view: CalibrationView, target: TargetSpec, blobs: BlobStore, session: Session) -> None:
    blob = get_blob(session, view.blob_sha256)
    if blob is not None and (blob.width or 0) * (blob.height or 0) > CHECK_MAX_PIXELS:
        view.not_found = f"larger than {CHECK_MAX_PIXELS // 1_000_000} MP: not checked here"
        return
    try:
        det = detect_target(load_pixels(blobs.path(view.blob_sha256)), target)
    except (TargetRejected, MeasurementError) as exc:
        view.not_found = str(exc)
        return
    # a partial view (ChArUco) keeps which target point each is, as a third column
    view.points = (
        det.points.tolist()
        if det.ids is None
        else [[x, y, int(i)] for (x, y), i in zip(det.points.tolist(), det.ids, strict=True)]
    )


def session_guide(
    session: Session, blobs: BlobStore, cal: CalibrationSession
) -> dict[str, CameraGuide]:
    """Per camera of the rig: the guide from the views detected so far. The caller commits
    (the detections are kept on the views)."""
    targets = session_targets(cal)
    todo = [v for v in cal.views if v.points is None and v.not_found is None]
    if todo:
        with detection_slot():
            start = time.monotonic()
            for view in todo:
                if time.monotonic() - start > BUDGET_S:
                    break
                _detect(view, targets[view.target_index], blobs, session)
    boards = [t.object_points() for t in targets]
    out = {}
    for cam in get_rig(session, cal.rig_id).cameras:
        # the reference plane's views show the board lying flat: no part of the intrinsics
        mine = [
            v
            for v in cal.views
            if v.camera_role == cam.role
            and not (
                cal.mode == "reference_plane" and v.filename.lower().startswith(REFERENCE_PREFIX)
            )
        ]
        found = [
            (np.asarray(v.points, dtype=np.float64), boards[v.target_index])
            for v in mine
            if v.points is not None
        ]
        points = [f[:, :2] for f, _ in found]
        objects = [obj if f.shape[1] == 2 else obj[f[:, 2].astype(int)] for f, obj in found]
        out[cam.role] = CameraGuide(
            capture_guide(points, objects, (cam.width, cam.height)),
            sum(v.points is None and v.not_found is None for v in mine),
            {v.filename: v.not_found for v in mine if v.points is None and v.not_found},
        )
    return out
