"""The demo seeded in a background thread, so that the service answers at once; its state
(preparing, ready, failed) for the dashboard, which says the demo is still being made."""

import logging
import threading
from dataclasses import dataclass
from typing import Literal

from app.context import Context
from app.services.submission import Dispatch

log = logging.getLogger(__name__)
DemoStateName = Literal["off", "preparing", "ready", "failed"]


@dataclass
class DemoState:
    state: DemoStateName = "off"
    message: str = ""


class DemoSeeding:
    """Seeds the demo once per data directory while the service already serves."""

    def __init__(self, ctx: Context, dispatch: Dispatch | None) -> None:
        self.status = DemoState("preparing", "rendering the demo's cells and submitting jobs")
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(ctx, dispatch), name="demo-seeding", daemon=True
        )

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 8.0) -> None:
        """Stop after the cell being made (its rendering cannot be cut short)."""
        self._stop.set()
        if self._thread.is_alive():
            log.info("finishing the demo cell being prepared before stopping")
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning("the demo was still being prepared at shutdown; the next start goes on")

    def _run(self, ctx: Context, dispatch: Dispatch | None) -> None:
        from app.demo import seed_demo  # the renderer and its cells: only for the demo

        try:
            jobs = seed_demo(ctx, dispatch, self._stop.is_set)
        except Exception as exc:
            log.exception("the demo could not be seeded")
            self.status = DemoState("failed", f"the demo could not be seeded: {exc}")
            return
        if jobs:
            self.status = DemoState("ready", f"demo seeded: jobs {jobs[0]} to {jobs[-1]}")
        else:
            where = ctx.settings.data_dir.resolve()
            self.status = DemoState(
                "ready", f"the demo's data are in {where} already: nothing seeded"
            )
            log.info("--demo: %s", self.status.message)
