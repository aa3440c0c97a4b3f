"""A pipeline's pictures and files as job artifacts: stored as blobs, then recorded."""

from typing import NamedTuple

import cv2
from sqlalchemy.orm import Session

from app.blobs import BlobStore
from app.db.models import Artifact
from app.services.uploads import record_blob
from measurement.pipelines.base import PipelineResult


class ArtifactFile(NamedTuple):
    """A stored blob to be recorded as one of the job's artifacts."""

    kind: str
    name: str
    media_type: str
    sha256: str
    size: int


def stored(blobs: BlobStore, kind: str, name: str, media_type: str, data: bytes) -> ArtifactFile:
    return ArtifactFile(kind, name, media_type, blobs.put_bytes(data), len(data))


def result_files(blobs: BlobStore, result: PipelineResult) -> list[ArtifactFile]:
    """The overlays as PNG (kind 'overlay') and the data files as given (kind 'file')."""
    out = []
    for overlay in result.overlays:
        ok, png = cv2.imencode(".png", overlay.image)
        if not ok:
            raise RuntimeError(f"could not encode overlay {overlay.name}")
        out.append(stored(blobs, "overlay", overlay.name, "image/png", png.tobytes()))
    for f in result.files:
        out.append(stored(blobs, "file", f.name, f.media_type, f.content))
    return out


def record_artifacts(s: Session, job_id: int, files: list[ArtifactFile]) -> None:
    for a in files:
        record_blob(s, sha256=a.sha256, size=a.size, media_type=a.media_type)
        s.add(
            Artifact(
                job_id=job_id,
                kind=a.kind,
                name=a.name,
                media_type=a.media_type,
                blob_sha256=a.sha256,
            )
        )
