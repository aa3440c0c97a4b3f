from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import func, select, text

from app.api.deps import CtxDep, SupervisorDep
from app.db.migrate import current_revision, head_revision
from app.db.models import Job
from app.demo_seeding import DemoSeeding, DemoState

router = APIRouter(tags=["operations"])


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz")
def readyz(ctx: CtxDep, supervisor: SupervisorDep) -> JSONResponse:
    """Database reachable and at the latest migration; the dispatch backend up (local pool
    running, or broker reachable), with its queue depth and the workers alive."""
    checks: dict[str, dict[str, object]] = {}
    queued = None
    try:
        with ctx.db.session() as s:
            s.execute(text("SELECT 1"))
            queued = s.scalar(select(func.count()).where(Job.status == "queued"))
        current, head = current_revision(ctx.db.engine), head_revision()
        checks["database"] = {"ok": current == head, "revision": current, "head": head}
    except Exception as exc:
        checks["database"] = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    if supervisor is not None:
        # Queue depth: the broker's own count where there is one (Celery), else queued jobs.
        d = {"queue_depth": queued, **supervisor.dispatcher.describe()}
        checks["workers"] = {"ok": bool(d["alive"]), **d}
    ready = all(bool(c["ok"]) for c in checks.values())
    return JSONResponse({"ready": ready, "checks": checks}, status_code=200 if ready else 503)


@router.get("/api/v1/demo", response_model=DemoState)
def demo(request: Request) -> DemoState:
    """Whether the demo (``cellgauge serve --demo``) is still being prepared: the service
    answers at once and seeds its cells in the background (off: no demo)."""
    seeding: DemoSeeding | None = request.app.state.demo
    return DemoState() if seeding is None else seeding.status
