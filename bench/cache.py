"""Renders kept on disk between bench runs (data/bench-cache/, ignored by git): the second
renderer takes minutes per 12 MP frame, and a scene renders the same every time.

A render's key holds everything it depends on: the scene's description (dataclasses and
arrays in full), the camera, the sample count, and the version of the scene code
(measurement.synthetic.pathtraced.VERSION)."""

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from measurement.synthetic import pathtraced
from measurement.synthetic.render import Radiance

CACHE = Path("data") / "bench-cache"


def _plain(value: Any) -> Any:
    """A JSON-able copy of a key: dataclasses as dicts, arrays as nested lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray | np.generic):
        return np.asarray(value).tolist()
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if callable(value):
        return getattr(value, "__qualname__", repr(value))
    return value


def cached_radiance(key: dict, make: Callable[[], Radiance]) -> Radiance:
    """The radiance image rendered for ``key``, made and stored if not there yet (float32;
    the depth map is not kept: NaN)."""
    full = {"version": pathtraced.VERSION, **_plain(key)}
    digest = hashlib.sha256(json.dumps(full, sort_keys=True).encode()).hexdigest()
    path = CACHE / f"{key.get('name', 'render')}-{digest[:16]}.npy"
    if path.exists():
        image = np.load(path)
    else:
        image = make().image.astype(np.float32)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial.npy")
        np.save(partial, image)
        os.replace(partial, path)  # a crash leaves no half-written render behind
    return Radiance(image, np.full(image.shape[:2], np.nan))
