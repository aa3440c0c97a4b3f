from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query

from app.api.deps import SessionDep
from app.api.schemas import TrendOut
from app.services.trends import capability, trend

router = APIRouter(tags=["trends"])


@router.get("/trends")
def feature_trend(
    session: SessionDep,
    recipe: Annotated[str, Query(description="Recipe name (every version)")],
    feature: str,
    limit: Annotated[int, Query(ge=2, le=5000, description="The newest N jobs")] = 100,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
) -> TrendOut:
    """A run chart: the feature's values over the recipe's succeeded jobs, oldest first,
    with mean, sigma and Cp / Cpk of the window."""
    unit, points = trend(
        session,
        recipe=recipe,
        feature=feature,
        limit=limit,
        created_after=created_after,
        created_before=created_before,
    )
    return TrendOut(
        recipe=recipe,
        feature=feature,
        unit=unit,
        points=list(points),
        capability=capability(points),
    )
