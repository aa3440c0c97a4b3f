"""Calibrated sphere artefacts (paper 003): each stored by name with its spheres as a CMM
measured them, and the check of its design (measurement.spheres.artefact) at the tolerances
asked for. (Job result files are app.services.artifacts.)"""

import dataclasses
import math
from typing import Any, BinaryIO

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import SphereArtefactRecord
from app.errors import Conflict, NotFound, Unprocessable
from measurement.errors import InvalidInput
from measurement.spheres.artefact import (
    MAX_BYTES,
    SphereArtefact,
    design_check,
    parse_cmm_csv,
    to_csv,
)
from measurement.spheres.recipe import SphereTargetParams

# the design is checked by default at the tolerances a sphere_target recipe identifies with
LENGTH_TOLERANCE_MM = SphereTargetParams.length_tolerance_mm
DIAMETER_TOLERANCE_MM = SphereTargetParams.diameter_tolerance_mm


def from_spheres(spheres: list[dict[str, Any]]) -> SphereArtefact:
    """The artefact of sphere rows {"id", "x", "y", "z", "diameter"} (mm), or a 422 saying
    why they cannot describe one (overlapping, on one line, an id twice)."""
    try:
        return SphereArtefact(
            tuple(s["id"] for s in spheres),
            np.array([[s["x"], s["y"], s["z"]] for s in spheres], np.float64).reshape(-1, 3),
            np.array([s["diameter"] for s in spheres], np.float64),
        )
    except InvalidInput as exc:
        raise Unprocessable(
            f"these spheres are no usable artefact: {exc}", "invalid_artefact"
        ) from exc


def from_cmm_csv(source: BinaryIO, filename: str) -> SphereArtefact:
    """The artefact of a CMM report (CSV: id, x, y, z, diameter), or a 422 naming the line."""
    content = source.read(MAX_BYTES + 1)  # one byte more: the parser refuses it by its size
    try:
        return parse_cmm_csv(content)
    except InvalidInput as exc:
        raise Unprocessable(f"'{filename}': {exc}", "invalid_cmm_csv") from exc


def spheres_of(artefact: SphereArtefact) -> list[dict[str, Any]]:
    return [
        {"id": name, "x": float(c[0]), "y": float(c[1]), "z": float(c[2]), "diameter": float(d)}
        for name, c, d in zip(artefact.ids, artefact.centres, artefact.diameters, strict=True)
    ]


def create_artefact(
    session: Session, *, name: str, description: str, artefact: SphereArtefact
) -> SphereArtefactRecord:
    if session.scalar(select(SphereArtefactRecord.id).where(SphereArtefactRecord.name == name)):
        raise Conflict(f"an artefact named '{name}' already exists", "artefact_exists")
    record = SphereArtefactRecord(name=name, description=description, spheres=spheres_of(artefact))
    session.add(record)
    session.flush()
    return record


def get_artefact(session: Session, artefact_id: int) -> SphereArtefactRecord:
    record = session.get(SphereArtefactRecord, artefact_id)
    if record is None:
        raise NotFound(f"artefact {artefact_id} does not exist", "artefact_not_found")
    return record


def list_artefacts(session: Session) -> list[SphereArtefactRecord]:
    return list(session.scalars(select(SphereArtefactRecord).order_by(SphereArtefactRecord.id)))


def stored(record: SphereArtefactRecord) -> SphereArtefact:
    return from_spheres(record.spheres)


def cmm_csv(record: SphereArtefactRecord) -> str:
    """The artefact as a CMM report that from_cmm_csv reads back exactly."""
    return to_csv(stored(record))


def design(
    artefact: SphereArtefact, length_tolerance_mm: float, diameter_tolerance_mm: float
) -> dict[str, Any]:
    """design_check as JSON: tuples as lists, an unbounded margin (no two labellings with
    compatible diameters, a single diameter class) as None."""
    try:
        found = design_check(artefact, length_tolerance_mm, diameter_tolerance_mm)
    except InvalidInput as exc:  # a tolerance that is no positive number
        raise Unprocessable(str(exc), "invalid_tolerance") from exc
    return {k: _json(v) for k, v in dataclasses.asdict(found).items()}


def _json(value: object) -> object:
    if isinstance(value, tuple | list):
        return [_json(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value
