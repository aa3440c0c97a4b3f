"""The 3D view behind the app's own port: /viewer/{job_id}/ serves viser's client page, whose
websocket (/viewer/{job_id}) is proxied to the job's viser server on the loopback."""

import asyncio
import contextlib
from pathlib import Path

import viser
import websockets
from fastapi import APIRouter, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, HTMLResponse
from starlette.websockets import WebSocketDisconnect

from app.api.deps import CtxDep
from app.errors import ServiceError
from app.viewer.load import load_view
from app.viewer.pool import JobViewer, ViewerPool
from app.viewer.snapshots import snapshot_page

router = APIRouter(prefix="/viewer", tags=["3D view"])
# The installed package's own client: its version must match the server's (subprotocol).
CLIENT = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
PROTOCOL = f"viser-v{viser.__version__}"


def pool(request: Request | WebSocket) -> ViewerPool:
    return request.app.state.viewers


@router.get("/{job_id}/", response_class=FileResponse)
def viewer_page(job_id: int, ctx: CtxDep) -> FileResponse:
    """The job's interactive 3D scene (viser). 404 for an unknown job, 409 for one without a
    scene; ``snapshot.html`` is the same scene as one self-contained page."""
    load_view(ctx, job_id)
    return FileResponse(CLIENT, media_type="text/html", headers={"Cache-Control": "no-store"})


@router.get("/{job_id}/snapshot.html", response_class=HTMLResponse)
def snapshot(job_id: int, ctx: CtxDep) -> HTMLResponse:
    """The job's 3D scene as a self-contained HTML page, for reports (built here the first
    time it is asked for, then kept as the job's ``scene_snapshot`` artifact)."""
    disposition = f'attachment; filename="job-{job_id}-scene.html"'
    return HTMLResponse(snapshot_page(ctx, job_id), headers={"Content-Disposition": disposition})


@router.websocket("/{job_id}")
async def viewer_socket(websocket: WebSocket, job_id: int) -> None:
    if PROTOCOL not in websocket.scope.get("subprotocols", []):
        await websocket.close(1002, f"this server speaks {PROTOCOL}; reload the page")
        return
    viewers = pool(websocket)
    try:
        viewer = await run_in_threadpool(viewers.open, job_id)
    except ServiceError as exc:
        await websocket.close(1011, exc.detail[:120])
        return
    try:
        await _relay(websocket, viewer)
    finally:
        await run_in_threadpool(viewers.close, viewer)


async def _relay(websocket: WebSocket, viewer: JobViewer) -> None:
    async with websockets.connect(viewer.url, subprotocols=[PROTOCOL], max_size=None) as upstream:  # type: ignore[list-item]
        await websocket.accept(subprotocol=PROTOCOL)

        # Either side may go first: the browser's tab closes (WebSocketDisconnect, or OSError
        # from the transport) or the viser server stops (ConnectionClosed); either ends both.
        gone = (WebSocketDisconnect, OSError, websockets.ConnectionClosed)

        async def up() -> None:
            with contextlib.suppress(*gone):
                while True:
                    msg = await websocket.receive()
                    if msg["type"] == "websocket.disconnect":
                        return
                    data = msg.get("bytes")
                    await upstream.send(data if data is not None else msg.get("text") or "")

        async def down() -> None:
            with contextlib.suppress(*gone):
                async for data in upstream:
                    if isinstance(data, bytes):
                        await websocket.send_bytes(data)
                    else:
                        await websocket.send_text(data)

        tasks = [asyncio.create_task(up()), asyncio.create_task(down())]
        _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for t in pending:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
    # already closed by the browser: a tab that closes is no error
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await websocket.close()
