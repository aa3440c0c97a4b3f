"""Upload checks (app/images.py): legal files that hand-written header parsers get wrong are
accepted; files whose header claims too many pixels are refused before they are decoded."""

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from app.images import InvalidImage, inspect_image

LIMIT = 10_000_000
PIXELS = (np.arange(48 * 64) % 251).astype(np.uint8).reshape(48, 64)


def test_jpeg_with_fill_bytes_before_a_marker(tmp_path: Path) -> None:
    ok, jpg = cv2.imencode(".jpg", PIXELS)
    assert ok
    data = jpg.tobytes()
    sof = data.index(b"\xff\xc0")
    path = tmp_path / "fill.jpg"
    # ITU T.81 B.1.1.2: any marker may be preceded by any number of 0xFF fill bytes
    path.write_bytes(data[:2] + b"\xff\xff" + data[2:sof] + b"\xff" + data[sof:])
    info = inspect_image(path, "fill.jpg", LIMIT)
    assert (info.media_type, info.width, info.height) == ("image/jpeg", 64, 48)


def test_bigtiff_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "big.tif"
    Image.fromarray(PIXELS).save(path, big_tiff=True)
    assert path.read_bytes()[:4] == b"II+\x00"  # BigTIFF's own magic, not classic TIFF's
    info = inspect_image(path, "big.tif", LIMIT)
    assert (info.media_type, info.width, info.height, info.bit_depth) == ("image/tiff", 64, 48, 8)


def _png_claiming(width: int, height: int) -> bytes:
    """A well-formed PNG header (valid CRC) for width x height, with one tiny data chunk."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\x00" * 16))
        + chunk(b"IEND", b"")
    )


@pytest.mark.parametrize("side", [5_000, 60_000])  # over our limit; over Pillow's bomb limit
def test_too_many_pixels_refused_from_the_header(tmp_path: Path, side: int) -> None:
    path = tmp_path / "huge.png"
    path.write_bytes(_png_claiming(side, side))
    with pytest.raises(InvalidImage, match=r"huge\.png.*pixels"):
        inspect_image(path, "huge.png", LIMIT)


def test_gif_is_named_as_not_an_image_we_take(tmp_path: Path) -> None:
    path = tmp_path / "anim.gif"
    Image.fromarray(PIXELS).save(path)
    with pytest.raises(InvalidImage, match=r"anim\.gif.*JPEG, PNG, TIFF, BMP or PGM/PPM expected"):
        inspect_image(path, "anim.gif", LIMIT)


def test_camera_jpeg_with_a_preview_is_a_jpeg(tmp_path: Path) -> None:
    """Cameras write JPEGs with embedded previews (MPF: Pillow calls them MPO)."""
    path = tmp_path / "dslr.jpg"
    rgb = Image.fromarray(PIXELS).convert("RGB")
    rgb.save(path, format="MPO", save_all=True, append_images=[rgb.resize((32, 24))])
    info = inspect_image(path, "dslr.jpg", LIMIT)
    assert (info.media_type, info.width, info.height, info.channels) == ("image/jpeg", 64, 48, 3)
