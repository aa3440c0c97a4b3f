"""A measurement's scene as job artifacts: scene.json (the Scene3D, for the live 3D view) and
scene.html (a self-contained viser page, for reports)."""

import json
from collections.abc import Iterable
from typing import NamedTuple, Protocol

from app.blobs import BlobStore
from app.viewer.build import FeatureMark, SceneView
from app.viewer.scene_json import scene_to_json
from app.viewer.servers import snapshot_html
from measurement.scene import Scene3D

SCENE_JSON = "scene.json"
SCENE_HTML = "scene.html"


class ArtifactFile(NamedTuple):
    """A stored blob to be recorded as one of the job's artifacts."""

    kind: str
    name: str
    media_type: str
    sha256: str
    size: int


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
        ArtifactFile("scene", SCENE_JSON, "application/json", blobs.put_bytes(data), len(data)),
        ArtifactFile("scene_snapshot", SCENE_HTML, "text/html", blobs.put_bytes(html), len(html)),
    ]
