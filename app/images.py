"""Checks an uploaded file is an image the pipelines can use, before it is stored."""

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np

MIN_SIDE = 8
MAGIC = {
    b"\xff\xd8\xff": "image/jpeg",
    b"\x89PNG\r\n\x1a\n": "image/png",
    b"II*\x00": "image/tiff",
    b"MM\x00*": "image/tiff",
    b"BM": "image/bmp",
}
PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


class InvalidImage(Exception):
    """The file is not a usable image; the message names the file and says why."""


@dataclass(frozen=True)
class ImageInfo:
    media_type: str
    width: int
    height: int
    channels: int
    bit_depth: int


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the first start-of-frame marker."""
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE):
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return w, h
        i += 2 + struct.unpack(">H", data[i + 2 : i + 4])[0]
    return None


def _tiff_size(f: BinaryIO) -> tuple[int, int] | None:
    """(width, height) from the first IFD (tags 256 and 257), wherever it lies in the file."""
    f.seek(0)
    head = f.read(8)
    order = "<" if head[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack(order + "I", head[4:8])
        f.seek(ifd)
        (count,) = struct.unpack(order + "H", f.read(2))
        table = f.read(12 * count)
        size: dict[int, int] = {}
        for k in range(count):
            entry = table[12 * k : 12 * k + 12]
            tag, kind = struct.unpack(order + "HH", entry[:4])
            if tag in (256, 257):
                fmt = order + ("H" if kind == 3 else "I")
                size[tag] = struct.unpack(fmt, entry[8 : 8 + struct.calcsize(fmt)])[0]
        return size[256], size[257]
    except (struct.error, KeyError):
        return None


def _header_size(media_type: str, head: bytes, f: BinaryIO) -> tuple[int, int] | None:
    """Image size from the header, so huge images are refused before they are decoded."""
    if media_type == "image/jpeg":
        return _jpeg_size(head)
    if media_type == "image/png" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    if media_type == "image/bmp" and len(head) >= 26:
        w, h = struct.unpack("<ii", head[18:26])
        return abs(w), abs(h)
    if media_type == "image/tiff":
        return _tiff_size(f)
    return None


def inspect_image(path: Path, filename: str, max_pixels: int) -> ImageInfo:
    """Decode the file once and describe it, or raise InvalidImage naming ``filename``."""
    with open(path, "rb") as f:
        head = f.read(1 << 20)
        f.seek(max(path.stat().st_size - 16, 0))
        tail = f.read()
        media_type = next((t for m, t in MAGIC.items() if head.startswith(m)), None)
        if media_type is None:
            raise InvalidImage(f"'{filename}' is not an image (JPEG, PNG, TIFF or BMP expected)")
        if media_type == "image/jpeg" and not tail.rstrip(b"\x00").endswith(b"\xff\xd9"):
            raise InvalidImage(f"'{filename}' is a truncated JPEG (no end-of-image marker)")
        if media_type == "image/png" and (
            len(head) < 24 + len(PNG_END) or not tail.endswith(PNG_END)
        ):
            raise InvalidImage(f"'{filename}' is a truncated PNG (no IEND chunk)")
        size = _header_size(media_type, head, f)
    if size is None:
        raise InvalidImage(f"'{filename}' has no readable image size in its header")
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
