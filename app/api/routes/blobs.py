from typing import Annotated, Literal

from fastapi import APIRouter, File, Query, UploadFile, status
from fastapi.responses import FileResponse

from app.api.deps import CtxDep, SessionDep
from app.api.schemas import BlobOut, UploadedImage
from app.errors import NotFound
from app.services.uploads import (
    FILE_MEDIA_TYPE,
    get_blob,
    record_file,
    record_image,
    store_file,
    store_image_file,
)

router = APIRouter(prefix="/blobs", tags=["images"])


@router.post("", status_code=status.HTTP_201_CREATED)
def upload_images(
    images: Annotated[
        list[UploadFile],
        File(description="JPEG, PNG, TIFF, BMP or PGM/PPM files (with kind=file: any files)"),
    ],
    ctx: CtxDep,
    kind: Annotated[
        Literal["image", "file"],
        Query(
            description="image: each file is checked as an image; file: a job's non-image "
            "input (a robot's TCP log), stored as given and checked by the pipeline when a job "
            "names it (POST /jobs: inputs[].kind)"
        ),
    ] = "image",
) -> list[UploadedImage]:
    """Store images (or files) once (by SHA-256) for jobs that reference them by hash."""
    if kind == "file":
        files = [
            store_file(ctx.blobs, ctx.settings, f.file, f.filename or "upload") for f in images
        ]
        with ctx.db.transaction() as s:
            for file in files:
                record_file(s, file)
        return [
            UploadedImage(
                filename=f.filename,
                sha256=f.sha256,
                size=f.size,
                media_type=FILE_MEDIA_TYPE,
                width=None,
                height=None,
                channels=None,
                bit_depth=None,
            )
            for f in files
        ]
    stored = [
        store_image_file(ctx.blobs, ctx.settings, f.file, f.filename or "upload") for f in images
    ]
    with ctx.db.transaction() as s:
        for img in stored:
            record_image(s, img)
    return [
        UploadedImage(
            filename=i.filename,
            sha256=i.sha256,
            size=i.size,
            media_type=i.info.media_type,
            width=i.info.width,
            height=i.info.height,
            channels=i.info.channels,
            bit_depth=i.info.bit_depth,
        )
        for i in stored
    ]


@router.get("/{sha256}/meta")
def blob_meta(sha256: str, session: SessionDep) -> BlobOut:
    blob = get_blob(session, sha256)
    if blob is None:
        raise NotFound(f"no stored file with hash {sha256}", "blob_not_found")
    return BlobOut.model_validate(blob)


@router.get("/{sha256}", response_class=FileResponse)
def download_blob(sha256: str, session: SessionDep, ctx: CtxDep) -> FileResponse:
    blob = get_blob(session, sha256)
    if blob is None or not ctx.blobs.exists(blob.sha256):
        raise NotFound(f"no stored file with hash {sha256}", "blob_not_found")
    # only pictures are shown in the page; anything else is a download, never sniffed
    inline = blob.media_type.startswith("image/") and "svg" not in blob.media_type
    return FileResponse(
        ctx.blobs.path(blob.sha256),
        media_type=blob.media_type,
        content_disposition_type="inline" if inline else "attachment",
        filename=None if inline else f"{blob.sha256[:16]}",
        headers={"X-Content-Type-Options": "nosniff"},
    )
