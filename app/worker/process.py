"""Setting up a worker process, the same under every dispatch backend.

Worker processes outlive a parent killed by a signal (see the integration notes) and would
go on running jobs nobody supervises, so each one asks the kernel to kill it with its parent
and also watches the parent pid (the kernel's signal follows the forking *thread*, and does
not exist outside Linux).
"""

import contextlib
import ctypes
import os
import signal
import threading
import time

from app.settings import Settings
from app.worker.runner import init_context

PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    with contextlib.suppress(OSError, AttributeError):  # not Linux: the watchdog still works
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)

    def watchdog() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, name="parent-watchdog", daemon=True).start()


def prepare_worker(settings: Settings, parent_pid: int) -> None:
    """Call first thing in a new worker process."""
    die_with_parent(parent_pid)
    import cv2

    cv2.setNumThreads(1)  # several workers share the cores; one thread each
    init_context(settings)
