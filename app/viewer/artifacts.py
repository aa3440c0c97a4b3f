"""A measurement's scene as a job artifact: scene.npz (the Scene3D, for the 3D view and its
HTML snapshot, app.viewer.snapshots: no viser server runs in a worker)."""

from collections.abc import Iterable
from typing import Protocol

from app.blobs import BlobStore
from app.services.artifacts import ArtifactFile, stored
from app.viewer.build import FeatureMark
from app.viewer.scene_codec import MEDIA_TYPE, encode_scene
from measurement.scene import Scene3D

SCENE_FILE = "scene.npz"


class FeatureLike(Protocol):
    """A stored feature result (FeatureResult rows)."""

    name: str
    measured: float | None
    unit: str
    passed: bool | None
    decision: str | None


def feature_marks(results: Iterable[FeatureLike]) -> dict[str, FeatureMark]:
    return {r.name: FeatureMark(r.name, r.measured, r.unit, r.passed, r.decision) for r in results}


def scene_artifact(blobs: BlobStore, scene: Scene3D) -> ArtifactFile:
    return stored(blobs, "scene", SCENE_FILE, MEDIA_TYPE, encode_scene(scene))
