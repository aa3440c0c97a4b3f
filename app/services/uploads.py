"""Uploaded images and files: streamed to disk, hashed, validated (images), stored once.

File I/O (staging, hashing, decoding) happens before any database transaction, so a large
upload never holds the database's write lock.
"""

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from app.blobs import BlobStore, BlobTooLarge
from app.db.models import Blob
from app.errors import PayloadTooLarge, Unprocessable
from app.images import ImageInfo, InvalidImage, inspect_image
from app.settings import Settings

MAX_NAME = 255  # the name columns' width
FILE_MEDIA_TYPE = "application/octet-stream"  # a job's file is read by its pipeline, not shown


def stored_name(filename: str) -> str:
    """An upload's file name as stored: one longer than MAX_NAME keeps its start (a camera
    role's prefix) and its end (the extension), joined by an ellipsis."""
    if len(filename) <= MAX_NAME:
        return filename
    return f"{filename[: MAX_NAME - 41]}…{filename[-40:]}"


@dataclass(frozen=True)
class StoredImage:
    sha256: str
    size: int
    filename: str
    info: ImageInfo


@contextmanager
def staged_image(
    blobs: BlobStore,
    settings: Settings,
    source: BinaryIO,
    filename: str,
    max_pixels: int | None = None,
) -> Iterator[tuple[str, int, Path, ImageInfo]]:
    """One upload staged and checked as an image: (sha256, size, staged path, info), the
    staged file removed afterwards unless committed inside. Too large an upload is a 413, a
    file that is not a usable image (also one found so inside) a 422 naming it."""
    limit = min(settings.max_image_pixels, max_pixels or settings.max_image_pixels)
    try:
        with blobs.staged(source, int(settings.max_upload_mb * 1e6)) as (sha, size, tmp):
            yield sha, size, tmp, inspect_image(tmp, filename, limit)
    except BlobTooLarge as exc:
        raise PayloadTooLarge(f"'{filename}': {exc}", "upload_too_large") from exc
    except InvalidImage as exc:
        raise Unprocessable(str(exc), "invalid_image") from exc


def store_image_file(
    blobs: BlobStore, settings: Settings, source: BinaryIO, filename: str
) -> StoredImage:
    """Validate one image and put it in the blob store (a no-op for content already there)."""
    with staged_image(blobs, settings, source, filename) as (sha, size, tmp, info):
        blobs.commit(tmp, sha)
    return StoredImage(sha, size, stored_name(filename), info)


@dataclass(frozen=True)
class StoredFile:
    sha256: str
    size: int
    filename: str


def store_file(blobs: BlobStore, settings: Settings, source: BinaryIO, filename: str) -> StoredFile:
    """Put a job's non-image input (a robot log) in the blob store as given: the pipeline's
    file slot checks it when a job names it."""
    try:
        with blobs.staged(source, int(settings.max_upload_mb * 1e6)) as (sha, size, tmp):
            blobs.commit(tmp, sha)
    except BlobTooLarge as exc:
        raise PayloadTooLarge(f"'{filename}': {exc}", "upload_too_large") from exc
    return StoredFile(sha, size, stored_name(filename))


def record_file(session: Session, file: StoredFile) -> None:
    record_blob(session, sha256=file.sha256, size=file.size, media_type=FILE_MEDIA_TYPE)


def record_blob(
    session: Session, *, sha256: str, size: int, media_type: str, info: ImageInfo | None = None
) -> None:
    """Insert the blob's row unless another request stored the same content first; an
    image's metadata is added to a row stored before as a file (the same bytes uploaded as
    one by mistake), which image jobs could not use otherwise."""
    values: dict[str, object] = {"sha256": sha256, "size": size, "media_type": media_type}
    insert = pg_insert if session.get_bind().dialect.name == "postgresql" else sqlite_insert
    if info is None:
        session.execute(insert(Blob).values(**values).on_conflict_do_nothing())
        return
    image = {
        "media_type": media_type,
        "width": info.width,
        "height": info.height,
        "channels": info.channels,
        "bit_depth": info.bit_depth,
    }
    session.execute(
        insert(Blob)
        .values(**(values | image))
        .on_conflict_do_update(index_elements=["sha256"], set_=image, where=Blob.width.is_(None))
    )


def record_image(session: Session, image: StoredImage) -> None:
    record_blob(
        session,
        sha256=image.sha256,
        size=image.size,
        media_type=image.info.media_type,
        info=image.info,
    )


def get_blob(session: Session, sha256: str) -> Blob | None:
    return session.get(Blob, sha256.lower())
