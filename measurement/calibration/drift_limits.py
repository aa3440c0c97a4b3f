"""What a drift check can say and its default alarm limit, apart from the check itself so
that settings and the database models read them without loading OpenCV."""

from typing import Literal

DriftVerdict = Literal["stable", "inconclusive", "watch", "drifting"]
DRIFT_VERDICTS: tuple[DriftVerdict, ...] = ("stable", "inconclusive", "watch", "drifting")
ALARM_PX = 0.5  # the default alarm limit: half a pixel moves a measured edge by as much
