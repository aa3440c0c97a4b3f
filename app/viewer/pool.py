"""A bounded pool of viser servers, one per job being viewed.

Why per job and not per client: a viser client handle does not tell which URL it came from,
so a per-client scene would need viser's private attributes to know its job; a server per
job is cheap (a thread, a few ms to start) and holds exactly one job's scene. People looking
at the same job share its server's scene; each of them gets an own camera, and an own
exaggeration slider and deviation arrows (per-client GUI and scene). The pool is bounded
(``viewer_max_servers``) so a crowd of open tabs cannot exhaust the host: a server without
viewers is stopped after ``viewer_idle_seconds``, or at once when a slot is needed.
"""

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import viser

from app.errors import ServiceError
from app.viewer.build import LABEL_ALL, SceneView, add_deviations, default_exaggeration
from app.viewer.servers import show, start_server, stop_server

log = logging.getLogger(__name__)


class ViewerBusy(ServiceError):
    status = 503


@dataclass
class JobViewer:
    """A running server for one job; ``viewers``: the proxied connections open on it."""

    job_id: int
    server: viser.ViserServer
    view: SceneView
    host: str
    idle_since: float
    viewers: int = 0

    @property
    def url(self) -> str:
        """Where the app's proxy reaches the server."""
        host = "127.0.0.1" if self.host in ("", "0.0.0.0", "::") else self.host
        return f"ws://{host}:{self.server.get_port()}"


class ViewerPool:
    """load(job_id) -> SceneView reads the job's scene (raising the API's errors); the pool
    starts, shares and stops the servers. clock: seconds, monotonic (a test's own clock)."""

    def __init__(
        self,
        load: Callable[[int], SceneView],
        *,
        host: str,
        port: int,
        max_servers: int,
        idle_seconds: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._load, self._clock = load, clock
        self._host, self._port = host, port
        self._max, self._idle = max_servers, idle_seconds
        self._viewers: dict[int, JobViewer] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reaper = threading.Thread(target=self._reap_loop, name="viewer-reaper", daemon=True)

    def start(self) -> None:
        self._reaper.start()

    def get(self, job_id: int) -> JobViewer | None:
        """The running server of a job, if any (for tests and the health of the pool)."""
        with self._lock:
            return self._viewers.get(job_id)

    def open(self, job_id: int) -> JobViewer:
        """The job's server, started if needed, with one more viewer counted on it; call
        :meth:`close` when that viewer leaves."""
        with self._lock:
            viewer = self._viewers.get(job_id)
        # Read (and check) the job outside the lock: NotFound / Conflict before any server
        # is started or evicted, and other jobs' viewers are not held up by the database.
        view = self._load(job_id) if viewer is None else viewer.view
        with self._lock:
            viewer = self._viewers.get(job_id)
            if viewer is None:
                self._make_room()
                viewer = self._start(view)
                self._viewers[job_id] = viewer
            viewer.viewers += 1
            return viewer

    def close(self, viewer: JobViewer) -> None:
        with self._lock:
            viewer.viewers -= 1
            if viewer.viewers == 0:
                viewer.idle_since = self._clock()

    def reap(self) -> list[int]:
        """Stop the servers nobody has looked at for idle_seconds; returns their job ids."""
        now = self._clock()
        with self._lock:
            idle = [
                v
                for v in self._viewers.values()
                if v.viewers == 0 and now - v.idle_since >= self._idle
            ]
            for v in idle:
                self._drop(v)
        return [v.job_id for v in idle]

    def shutdown(self) -> None:
        self._stop.set()
        if self._reaper.is_alive():
            self._reaper.join()
        with self._lock:
            for v in list(self._viewers.values()):
                self._drop(v)

    def _reap_loop(self) -> None:
        while not self._stop.wait(min(self._idle / 4, 5.0)):
            try:
                self.reap()
            except Exception:  # keep reaping; a failed stop is logged and retried next round
                log.exception("stopping idle 3D viewers failed")

    def _make_room(self) -> None:
        if len(self._viewers) < self._max:
            return
        idle = [v for v in self._viewers.values() if v.viewers == 0]
        if not idle:
            raise ViewerBusy(
                f"all {self._max} 3D views are in use; close one or try again shortly",
                "viewer_busy",
            )
        self._drop(min(idle, key=lambda v: v.idle_since))

    def _start(self, view: SceneView) -> JobViewer:
        job_id = view.job_id
        port = 0 if self._port == 0 else self._port + len(self._viewers)
        server = start_server(self._host, port)
        try:
            show(server, view)

            def on_connect(client: viser.ClientHandle) -> None:
                client_controls(client, view)

            server.on_client_connect(on_connect)
        except Exception:
            stop_server(server)
            raise
        log.info("3D view of job %s on port %s", job_id, server.get_port())
        return JobViewer(job_id, server, view, self._host, idle_since=self._clock())

    def _drop(self, viewer: JobViewer) -> None:
        del self._viewers[viewer.job_id]
        stop_server(viewer.server)


def client_controls(
    client: viser.ClientHandle, view: SceneView
) -> viser.GuiSliderHandle[float] | None:
    """Each viewer's own deviation arrows with an exaggeration slider (returned; None without
    deviations), above the feature table (folded for a job of many features)."""
    slider = None
    if view.scene.deviations:
        factor = default_exaggeration(view)
        slider = client.gui.add_slider(
            "Deviation x", min=1.0, max=max(1000.0, factor), step=1.0, initial_value=factor
        )
        add_deviations(client.scene, view, factor)

        @slider.on_update
        def _(_: object) -> None:
            add_deviations(client.scene, view, float(slider.value))

    title = f"Features ({len(view.features)})"
    with client.gui.add_folder(title, expand_by_default=len(view.features) <= LABEL_ALL):
        client.gui.add_markdown(_feature_table(view))
    return slider


def _feature_table(view: SceneView) -> str:
    head = [f"**Job {view.job_id}**, {view.scene.frame} frame, mm", "", "| feature | result |"]
    rows = [f"| {m.name} | {m.result} |" for m in view.features.values()]
    return "\n".join([*head, "|---|---|", *rows])
