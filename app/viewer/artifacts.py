"""A measurement's scene as job artifacts: scene.json (the Scene3D, for the live 3D view) and
scene.html (a self-contained viser page, for reports)."""

import json
from collections.abc import Iterable
from typing import Protocol

from app.blobs import BlobStore
from app.services.artifacts import ArtifactFile, stored
from app.viewer.build import FeatureMark, SceneView
from app.viewer.scene_json import scene_to_json
from app.viewer.servers import snapshot_html
from measurement.scene import Scene3D

SCENE_JSON = "scene.json"
SCENE_HTML = "scene.html"


class FeatureLike(Protocol):
    """A stored or about-to-be-stored feature result (FeatureResult rows)."""

    name: str
    measured: float | None
    unit: str
    passed: bool | None


def feature_marks(results: Iterable[FeatureLike]) -> dict[str, FeatureMark]:
    return {r.name: FeatureMark(r.name, r.measured, r.unit, r.passed) for r in results}


def scene_artifacts(
    blobs: BlobStore, job_id: int, scene: Scene3D, results: Iterable[FeatureLike]
) -> list[ArtifactFile]:
    data = json.dumps(scene_to_json(scene)).encode()
    html = snapshot_html(SceneView(job_id, scene, feature_marks(results))).encode()
    return [
        stored(blobs, "scene", SCENE_JSON, "application/json", data),
        stored(blobs, "scene_snapshot", SCENE_HTML, "text/html", html),
    ]
