from fastapi import APIRouter
from fastapi.responses import JSONResponse
from sqlalchemy import text

from app.api.deps import CtxDep, SupervisorDep
from app.db.migrate import current_revision, head_revision

router = APIRouter(tags=["operations"])


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz")
def readyz(ctx: CtxDep, supervisor: SupervisorDep) -> JSONResponse:
    """Database reachable and at the latest migration; workers running (if this process has
    any)."""
    checks: dict[str, object] = {}
    try:
        with ctx.db.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        current, head = current_revision(ctx.db.engine), head_revision()
        checks["database"] = {"ok": current == head, "revision": current, "head": head}
    except Exception as exc:
        checks["database"] = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    if supervisor is not None:
        d = supervisor.dispatcher.describe()
        checks["workers"] = {"ok": bool(d["alive"]), **d}
    ready = all(bool(c["ok"]) for c in checks.values())  # type: ignore[index]
    return JSONResponse({"ready": ready, "checks": checks}, status_code=200 if ready else 503)
