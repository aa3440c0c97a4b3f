"""Scene3D <-> bytes: the form a job's scene is stored in (artifact kind "scene").

One type-driven codec: the scene's dataclasses are walked by their fields, every array goes
into an .npz archive as binary (a 0.5 M-point cloud is 6 MB of float32, not 30 MB of JSON),
and the structure around them into the archive's JSON header. Reading follows the type hints,
so a new primitive needs no code here. Scenes stored as JSON (format 1, before the binary
archive) are read by the same walk.
"""

import io
import json
import types
import typing
import zipfile
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np

from measurement.scene import Scene3D

SCENE_FORMAT = 2  # bumped when the structure changes; readers refuse what they do not know
MEDIA_TYPE = "application/x-npz"
HEADER = "scene.json"


def encode_scene(scene: Scene3D) -> bytes:
    arrays: dict[str, np.ndarray] = {}
    structure = {"format": SCENE_FORMAT, "scene": _encode(scene, arrays)}
    arrays[HEADER] = np.frombuffer(json.dumps(structure).encode(), dtype=np.uint8)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:  # np.load reads it
        for key, array in arrays.items():
            with archive.open(f"{key}.npy", "w") as f:
                np.lib.format.write_array(f, np.ascontiguousarray(array), allow_pickle=False)
    return out.getvalue()


def decode_scene(data: bytes) -> Scene3D:
    """The inverse of :func:`encode_scene`; ValueError for what it cannot read."""
    if data[:1] == b"{":  # format 1: the whole scene as JSON, arrays as nested lists
        legacy = json.loads(data)
        if legacy.get("format") != 1:
            raise ValueError(f"scene format {legacy.get('format')!r} is not known")
        return _decode(Scene3D, legacy, {})
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    if HEADER not in arrays:
        raise ValueError("not a stored scene: the archive has no header")
    structure = json.loads(arrays.pop(HEADER).tobytes())
    if structure.get("format") != SCENE_FORMAT:
        raise ValueError(f"scene format {structure.get('format')!r} is not {SCENE_FORMAT}")
    return _decode(Scene3D, structure["scene"], arrays)


def _encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = value
        return {"$array": key}
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _encode(getattr(value, f.name), arrays) for f in fields(value)}
    if isinstance(value, tuple | list):
        return [_encode(v, arrays) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _decode(kind: Any, value: Any, arrays: dict[str, np.ndarray]) -> Any:
    """``value`` (JSON) as the type ``kind``: dataclasses field by field, arrays from the
    archive (or from nested lists), tuples element by element."""
    if value is None:
        return None
    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        (inner,) = [a for a in typing.get_args(kind) if a is not type(None)]
        return _decode(inner, value, arrays)
    if kind is np.ndarray:
        if isinstance(value, dict):
            return arrays[value["$array"]]
        return np.asarray(value, dtype=np.float64)
    if isinstance(kind, type) and is_dataclass(kind):
        hints = typing.get_type_hints(kind)
        return kind(
            **{
                f.name: _decode(hints[f.name], value[f.name], arrays)
                for f in fields(kind)
                if f.name in value
            }
        )
    if origin is tuple:
        args = typing.get_args(kind)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(args[0], v, arrays) for v in value)
        return tuple(_decode(a, v, arrays) for a, v in zip(args, value, strict=True))
    return value
