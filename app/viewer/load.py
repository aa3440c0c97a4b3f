"""A job's SceneView from the database and the blob store (for the live 3D view)."""

from app.context import Context
from app.errors import Conflict
from app.services.jobs import get_job
from app.viewer.artifacts import feature_marks
from app.viewer.build import SceneView
from app.viewer.scene_codec import decode_scene


def load_view(ctx: Context, job_id: int) -> SceneView:
    """NotFound for an unknown job; Conflict for a job without a stored scene."""
    with ctx.db.session() as s:
        job = get_job(s, job_id)
        art = next((a for a in job.artifacts if a.kind == "scene"), None)
        if art is None:
            raise Conflict(
                f"job {job_id} ({job.status}) has no 3D scene: only finished measurements "
                "whose pipeline reconstructs geometry have one",
                "no_scene",
            )
        sha, marks = art.blob_sha256, feature_marks(job.results)
    return SceneView(job_id, decode_scene(ctx.blobs.path(sha).read_bytes()), marks)
