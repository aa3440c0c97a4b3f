"""Starting and stopping viser servers quietly (viser prints a banner on each)."""

import contextlib
import io
import threading
from collections.abc import Iterator

import viser

from app.viewer.build import (
    SceneView,
    add_deviations,
    add_scene,
    default_exaggeration,
    initial_camera,
)

_QUIET = threading.Lock()


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    # viser's banner and stop notice go through rich to sys.stdout whatever ``verbose`` says;
    # they name the internal port, which people must not use (the app proxies it). Logging
    # handlers keep the stream they were given, so no log line is lost meanwhile.
    with _QUIET, contextlib.redirect_stdout(io.StringIO()):  # sys.stdout is process-wide
        yield


def start_server(host: str, port: int) -> viser.ViserServer:
    """A server on host:port (port 0: any free one; read it with get_port())."""
    with _quiet():
        return viser.ViserServer(host=host, port=port, verbose=False)


def stop_server(server: viser.ViserServer) -> None:
    with _quiet():
        server.stop()


def show(server: viser.ViserServer, view: SceneView) -> None:
    """The job's static scene on the server, seen from a three-quarter view."""
    add_scene(server.scene, view)
    start = initial_camera(view)
    cam = server.initial_camera
    cam.position, cam.look_at, cam.up = start.position, start.look_at, start.up
    cam.near, cam.far = start.near, start.far


def snapshot_html(view: SceneView) -> str:
    """A self-contained HTML page of the scene (deviations at the default exaggeration)."""
    server = start_server("127.0.0.1", 0)
    try:
        show(server, view)
        add_deviations(server.scene, view, default_exaggeration(view))
        return server.scene.as_html()
    finally:
        stop_server(server)
