from typing import Annotated

from fastapi import APIRouter, File, Form, Query, Response, UploadFile, status
from sqlalchemy.orm import Session

from app.api.deps import CtxDep, SessionDep
from app.api.schemas import ArtefactDetailOut, ArtefactIn, ArtefactOut, DesignCheckOut
from app.context import Context
from app.db.models import SphereArtefactRecord
from app.services import sphere_artefacts
from app.services.sphere_artefacts import DIAMETER_TOLERANCE_MM, LENGTH_TOLERANCE_MM
from measurement.spheres.artefact import SphereArtefact

router = APIRouter(prefix="/artefacts", tags=["artefacts"])
Name = Annotated[str, Form(min_length=1, max_length=100)]
LengthTolerance = Annotated[
    float,
    Query(
        gt=0,
        le=50,
        allow_inf_nan=False,
        description="The matcher's tolerance on a centre distance, mm",
    ),
]
DiameterTolerance = Annotated[
    float,
    Query(
        gt=0, le=50, allow_inf_nan=False, description="The matcher's tolerance on a diameter, mm"
    ),
]


def _detail(
    record: SphereArtefactRecord, artefact: SphereArtefact, length_mm: float, diameter_mm: float
) -> ArtefactDetailOut:
    check = sphere_artefacts.design(artefact, length_mm, diameter_mm)
    return ArtefactDetailOut(
        **ArtefactOut.model_validate(record).model_dump(),
        design_check=DesignCheckOut(
            length_tolerance_mm=length_mm, diameter_tolerance_mm=diameter_mm, **check
        ),
    )


def _create(
    ctx: Context, name: str, description: str, artefact: SphereArtefact
) -> ArtefactDetailOut:
    def work(s: Session) -> ArtefactDetailOut:
        record = sphere_artefacts.create_artefact(
            s, name=name, description=description, artefact=artefact
        )
        return _detail(record, artefact, LENGTH_TOLERANCE_MM, DIAMETER_TOLERANCE_MM)

    return ctx.db.retrying(work)


@router.post("", status_code=status.HTTP_201_CREATED)
def create_artefact(body: ArtefactIn, ctx: CtxDep) -> ArtefactDetailOut:
    """A sphere artefact from its spheres as calibrated (a CMM: centres and diameters, mm, in
    the artefact's frame), with its design check at the default tolerances."""
    artefact = sphere_artefacts.from_spheres([s.model_dump() for s in body.spheres])
    return _create(ctx, body.name, body.description, artefact)


@router.post("/upload", status_code=status.HTTP_201_CREATED)
def upload_artefact(
    ctx: CtxDep,
    name: Name,
    file: Annotated[
        UploadFile,
        File(
            description="The CMM report: CSV (comma or semicolon separated, UTF-8) whose "
            "header names id, x, y, z, diameter (mm; other columns ignored), at most 1 MB"
        ),
    ],
    description: Annotated[str, Form()] = "",
) -> ArtefactDetailOut:
    """A sphere artefact from its CMM report, with its design check at the default
    tolerances; a report that cannot be read is refused (422) naming its line."""
    artefact = sphere_artefacts.from_cmm_csv(file.file, file.filename or "upload")
    return _create(ctx, name, description, artefact)


@router.get("")
def list_artefacts(session: SessionDep) -> list[ArtefactOut]:
    return [ArtefactOut.model_validate(r) for r in sphere_artefacts.list_artefacts(session)]


@router.get("/{artefact_id}")
def get_artefact(
    artefact_id: int,
    session: SessionDep,
    length_tolerance_mm: LengthTolerance = LENGTH_TOLERANCE_MM,
    diameter_tolerance_mm: DiameterTolerance = DIAMETER_TOLERANCE_MM,
) -> ArtefactDetailOut:
    """The artefact with its spheres and the check of its design at these tolerances:
    whether any three visible spheres identify themselves, and where not, which and by how
    much."""
    record = sphere_artefacts.get_artefact(session, artefact_id)
    artefact = sphere_artefacts.stored(record)
    return _detail(record, artefact, length_tolerance_mm, diameter_tolerance_mm)


@router.get("/{artefact_id}/cmm.csv", response_class=Response)
def artefact_csv(artefact_id: int, session: SessionDep) -> Response:
    """The artefact's spheres as a CMM report that POST /artefacts/upload reads back exactly."""
    record = sphere_artefacts.get_artefact(session, artefact_id)
    return Response(
        sphere_artefacts.cmm_csv(record),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="artefact-{artefact_id}.csv"'},
    )
