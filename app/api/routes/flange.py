from typing import Annotated

from fastapi import APIRouter, File, Form, UploadFile

from app.api.deps import CtxDep
from app.api.schemas import RingThresholdsOut
from app.services.ring_colours import marked_box, propose_ring_colours
from app.services.target_check import data_url

router = APIRouter(prefix="/pipelines/flange_pose", tags=["recipes"])


@router.post("/propose-thresholds")
def propose_thresholds(
    ctx: CtxDep,
    image: Annotated[UploadFile, File(description="A colour capture showing the ring")],
    x: Annotated[int | None, Form(description="A point clicked on the ring, px")] = None,
    y: Annotated[int | None, Form(description="(with x)")] = None,
    box: Annotated[
        str | None, Form(description='Or a box drawn on the ring: "x0,y0,x1,y1", px')
    ] = None,
) -> RingThresholdsOut:
    """HSV thresholds for a flange_pose recipe's ring colour, from a point or a box marked on
    the ring in one image, with what they select and whether the pipeline's ring finder sees
    the ring with them. Nothing is stored."""
    mark = marked_box(x, y, box)
    found = propose_ring_colours(
        ctx.blobs, ctx.settings, image.file, image.filename or "image", mark
    )
    p = found.proposal
    return RingThresholdsOut(
        hsv_lower=p.colours.lower,
        hsv_upper=p.colours.upper,
        marked_area_px=p.marked_area_px,
        mask_area_px=p.mask_area_px,
        ring_found=found.ring_problem is None,
        ring_problem=found.ring_problem,
        preview=data_url(found.preview_png),
    )
