"""A job's 3D scene as one self-contained HTML page, for reports: built by the web process the
first time it is asked for (a viser server for a moment), then kept as the job's artifact."""

import threading

from app.context import Context
from app.services.artifacts import record_artifacts, stored
from app.services.jobs import get_job
from app.viewer.load import load_view
from app.viewer.servers import snapshot_html

SNAPSHOT_FILE = "scene.html"
_BUILDING = threading.Lock()  # one build at a time: each starts a viser server for a moment


def _stored(ctx: Context, job_id: int) -> str | None:
    with ctx.db.session() as s:
        job = get_job(s, job_id)
        return next((a.blob_sha256 for a in job.artifacts if a.kind == "scene_snapshot"), None)


def snapshot_page(ctx: Context, job_id: int) -> bytes:
    """NotFound for an unknown job, Conflict for one without a scene (as load_view). One
    already built is read without waiting for another job's build."""
    sha = _stored(ctx, job_id)
    if sha is not None:
        return ctx.blobs.path(sha).read_bytes()
    with _BUILDING:
        sha = _stored(ctx, job_id)  # built while this request waited
        if sha is None:
            html = snapshot_html(load_view(ctx, job_id)).encode()
            page = stored(ctx.blobs, "scene_snapshot", SNAPSHOT_FILE, "text/html", html)
            with ctx.db.transaction() as s:
                record_artifacts(s, job_id, [page])
            return html
    return ctx.blobs.path(sha).read_bytes()
