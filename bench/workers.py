"""`cellgauge worker` processes started beside a test or benchmark, with its settings."""

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import psutil
import redis

from app.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def start_worker(settings: Settings, processes: int, log: Path) -> subprocess.Popen[bytes]:
    """The worker dies with the calling thread's process, even when that is killed."""
    env = os.environ | settings.as_environ() | {"PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "app.cli", "worker", "--workers", str(processes)]
    return subprocess.Popen(
        ["setpriv", "--pdeathsig", "KILL", *command],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=log.open("ab"),
        start_new_session=True,
    )


def wait_until_alive(
    worker: subprocess.Popen[bytes], nodes: Callable[[], list[str]], log: Path
) -> None:
    """Until the worker answers pings; nodes() gives the names of the workers answering."""
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if any(n.startswith(f"cellgauge.{worker.pid}@") for n in nodes()):
            return
        if worker.poll() is not None:
            raise AssertionError(f"the worker exited with {worker.returncode}:\n{log.read_text()}")
    raise AssertionError(f"the worker did not answer pings:\n{log.read_text()}")


def children(pid: int) -> list[int]:
    out = subprocess.run(
        ["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True
    ).stdout
    return [int(p) for p in out.split()]


def alive(pid: int) -> bool:
    """The process runs (a zombie, or one vanishing while it is looked at, does not)."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def stop(worker: subprocess.Popen[bytes]) -> None:
    if worker.poll() is None:
        os.killpg(worker.pid, signal.SIGKILL)
    worker.wait()


def forget_queue(broker_url: str, queue: str) -> None:
    """Delete a finished run's queue, its bindings and its control exchange from Redis."""
    r = redis.Redis.from_url(broker_url)
    r.delete(queue, *r.keys(f"_kombu.binding*.{queue}*"))
    r.close()
