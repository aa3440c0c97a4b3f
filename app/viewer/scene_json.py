"""Scene3D <-> JSON: the form a job's scene is stored in (artifact kind "scene")."""

from typing import Any

import numpy as np

from measurement.scene import (
    Scene3D,
    SceneCamera,
    SceneCurve,
    SceneDeviation,
    ScenePlane,
    ScenePoints,
)

SCENE_FORMAT = 1  # bumped when the JSON changes shape; readers refuse what they do not know


def scene_to_json(scene: Scene3D) -> dict[str, Any]:
    """Plain JSON: arrays as nested lists in mm, in the scene's frame."""
    return {
        "format": SCENE_FORMAT,
        "frame": scene.frame,
        "points": [
            {"name": p.name, "feature": p.feature, "points": _rows(p.points)} for p in scene.points
        ],
        "curves": [
            {"name": c.name, "feature": c.feature, "points": _rows(c.points)} for c in scene.curves
        ],
        "planes": [
            {
                "name": p.name,
                "feature": p.feature,
                "centre": _rows(p.centre),
                "normal": _rows(p.normal),
                "size": [float(v) for v in p.size],
            }
            for p in scene.planes
        ],
        "deviations": [
            {
                "name": d.name,
                "feature": d.feature,
                "nominal": _rows(d.nominal),
                "measured": _rows(d.measured),
            }
            for d in scene.deviations
        ],
        "cameras": [
            {
                "role": c.role,
                "R_scene_cam": _rows(c.R_scene_cam),
                "t_scene_cam": _rows(c.t_scene_cam),
                "camera_matrix": _rows(c.camera_matrix),
                "width": int(c.width),
                "height": int(c.height),
            }
            for c in scene.cameras
        ],
    }


def scene_from_json(data: dict[str, Any]) -> Scene3D:
    """The inverse of :func:`scene_to_json`; ValueError for another format."""
    if data.get("format") != SCENE_FORMAT:
        raise ValueError(f"scene format {data.get('format')!r} is not {SCENE_FORMAT}")
    return Scene3D(
        frame=data["frame"],
        points=tuple(
            ScenePoints(p["name"], _array(p["points"], (-1, 3)), p["feature"])
            for p in data["points"]
        ),
        curves=tuple(
            SceneCurve(c["name"], _array(c["points"], (-1, 3)), c["feature"])
            for c in data["curves"]
        ),
        planes=tuple(
            ScenePlane(
                p["name"],
                _array(p["centre"], (3,)),
                _array(p["normal"], (3,)),
                (float(p["size"][0]), float(p["size"][1])),
                p["feature"],
            )
            for p in data["planes"]
        ),
        deviations=tuple(
            SceneDeviation(
                d["name"], _array(d["nominal"], (3,)), _array(d["measured"], (3,)), d["feature"]
            )
            for d in data["deviations"]
        ),
        cameras=tuple(
            SceneCamera(
                c["role"],
                _array(c["R_scene_cam"], (3, 3)),
                _array(c["t_scene_cam"], (3,)),
                _array(c["camera_matrix"], (3, 3)),
                int(c["width"]),
                int(c["height"]),
            )
            for c in data["cameras"]
        ),
    )


def _rows(a: np.ndarray) -> Any:
    return np.asarray(a, dtype=np.float64).tolist()


def _array(values: Any, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(shape)
