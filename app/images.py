"""Checks an uploaded file is an image the pipelines can use, before it is stored."""

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

MIN_SIDE = 8
# the only decoders Pillow may try on an upload (PPM: also PGM, what many machine-vision
# cameras' tools save)
OPENED = ["JPEG", "PNG", "TIFF", "BMP", "PPM"]
# Pillow's format names -> the media types the pipelines decode (through OpenCV); MPO is a
# camera JPEG with embedded previews (Pillow's JPEG decoder reports it)
MEDIA_TYPES = {
    "JPEG": "image/jpeg",
    "MPO": "image/jpeg",
    "PNG": "image/png",
    "TIFF": "image/tiff",
    "BMP": "image/bmp",
    "PPM": "image/x-portable-anymap",
}
# The pixel limit is the service's (max_pixels, checked from the header below), not Pillow's
# decompression-bomb default, which would warn or refuse within a configured limit.
Image.MAX_IMAGE_PIXELS = None
PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


class InvalidImage(Exception):
    """The file is not a usable image; the message names the file and says why."""

    code = "invalid_image"


@dataclass(frozen=True)
class ImageInfo:
    media_type: str
    width: int
    height: int
    channels: int
    bit_depth: int


def _header(path: Path, filename: str) -> tuple[str, tuple[int, int]]:
    """Media type and (width, height) read by Pillow from the header alone, so a huge image is
    refused before it is decoded (Pillow parses the markers and IFDs: JPEG fill bytes,
    BigTIFF and the rest that a hand-written parser gets wrong)."""
    try:
        with Image.open(path, formats=OPENED) as img:
            fmt, size = img.format, img.size
    except UnidentifiedImageError:
        fmt, size = None, (0, 0)
    except (OSError, ValueError, SyntaxError) as exc:  # a header Pillow recognised but not read
        raise InvalidImage(f"'{filename}' has an unreadable image header: {exc}") from exc
    media_type = MEDIA_TYPES.get(fmt or "")
    if media_type is None:
        raise InvalidImage(
            f"'{filename}' is not an image (JPEG, PNG, TIFF, BMP or PGM/PPM expected)"
        )
    return media_type, size


def _check_complete(path: Path, media_type: str, filename: str) -> None:
    """A truncated upload (a transfer cut short) names itself instead of decoding half-grey."""
    with open(path, "rb") as f:
        f.seek(max(path.stat().st_size - 16, 0))
        tail = f.read()
    if media_type == "image/jpeg" and not tail.rstrip(b"\x00").endswith(b"\xff\xd9"):
        raise InvalidImage(f"'{filename}' is a truncated JPEG (no end-of-image marker)")
    if media_type == "image/png" and not tail.endswith(PNG_END):
        raise InvalidImage(f"'{filename}' is a truncated PNG (no IEND chunk)")


def inspect_image(path: Path, filename: str, max_pixels: int) -> ImageInfo:
    """Decode the file once and describe it, or raise InvalidImage naming ``filename``."""
    media_type, size = _header(path, filename)
    _check_complete(path, media_type, filename)
    if size[0] * size[1] > max_pixels:
        raise InvalidImage(
            f"'{filename}' has {size[0]}x{size[1]} pixels, more than the limit of {max_pixels}"
        )
    pixels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if pixels is None:
        raise InvalidImage(f"'{filename}' could not be decoded: the file is corrupt")
    return describe(pixels, media_type, filename, max_pixels)


def describe(pixels: np.ndarray, media_type: str, filename: str, max_pixels: int) -> ImageInfo:
    h, w = pixels.shape[:2]
    channels = 1 if pixels.ndim == 2 else pixels.shape[2]
    if pixels.dtype == np.uint8:
        depth = 8
    elif pixels.dtype == np.uint16:
        depth = 16
    else:
        raise InvalidImage(f"'{filename}' has {pixels.dtype} pixels; 8 or 16 bit expected")
    if min(h, w) < MIN_SIDE or h * w > max_pixels:
        raise InvalidImage(
            f"'{filename}' is {w}x{h} pixels: sides of at least {MIN_SIDE} and at most "
            f"{max_pixels} pixels in all are accepted"
        )
    if channels not in (1, 3, 4):
        raise InvalidImage(f"'{filename}' has {channels} channels; 1, 3 or 4 expected")
    return ImageInfo(media_type, w, h, channels, depth)


def load_pixels(path: Path) -> np.ndarray:
    """Decode a stored image as it was uploaded (grey or BGR, 8 or 16 bit)."""
    pixels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if pixels is None:
        raise InvalidImage(f"stored image {path.name} could not be decoded")
    return pixels
