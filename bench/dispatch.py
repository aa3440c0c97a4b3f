"""Dispatch backends on one workload: the local pool against Celery with 1 and 2 processes.

The workload is a circle_gauge job on a rendered 640x480 hole image, on PostgreSQL (Redis for
Celery), submitted as the API does: the job row committed, then its id handed to the
dispatcher. Each backend has its own database; all three run side by side and the rounds
interleave them, so a change in the machine's load (it is shared) hits all alike. Measures:
- jobs per minute: a batch submitted at once, from the first commit to the last final status
  (the best round);
- dispatch overhead: with idle workers, one job at a time, the time from the job's commit to
  its claim by a runner (the runner's own work is the same under every backend).
"""

import io
import statistics
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url

from app.context import Context
from app.db.migrate import upgrade
from app.db.models import Job
from app.services import calibrations, recipes, rigs
from app.services.jobs import InputRef, JobRequest
from app.services.submission import submit_job
from app.services.uploads import record_image, store_image_file
from app.settings import Settings
from app.worker.dispatch import Dispatcher
from app.worker.local_pool import LocalPoolDispatcher
from app.worker.supervisor import Supervisor
from bench.workers import forget_queue, start_worker, stop, wait_until_alive
from measurement.camera import Calibration
from measurement.synthetic.plane_disk import demo_scene, render_plane_disk

POSTGRES_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
REDIS = "redis://127.0.0.1:6379/0"
FINAL = ("succeeded", "failed", "cancelled")


@contextmanager
def scratch_database() -> Iterator[str]:
    name = f"cg_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(POSTGRES_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield str(make_url(POSTGRES_ADMIN).set(database=name))
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
        admin.dispose()


def hole_job(ctx: Context) -> JobRequest:
    """A calibrated one-camera rig, a 16 mm hole recipe and one rendered part."""
    scene = demo_scene(radius_mm=8.0)
    ok, png = cv2.imencode(".png", render_plane_disk(scene, np.random.default_rng(0)))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    image = store_image_file(ctx.blobs, ctx.settings, io.BytesIO(png.tobytes()), "hole.png")
    cam = scene.camera
    with ctx.db.transaction() as s:
        record_image(s, image)
        rig = rigs.create_rig(
            s,
            name="bench",
            description="",
            cameras=[{"role": "c1", "width": cam.width, "height": cam.height}],
        )
        cal = calibrations.import_exact(
            s,
            rig_id=rig.id,
            name="renderer truth",
            mode="reference_plane",
            camera_model="pinhole",
            calibration=Calibration({"c1": cam}, {"c1": scene.plane}),
        )
        recipe = recipes.create_recipe(
            s,
            name="hole",
            pipeline="circle_gauge",
            params={"polarity": "dark_on_light"},
            features=[{"name": "diameter", "nominal": 16.0, "lower_tol": -0.05, "upper_tol": 0.05}],
            description="",
        )
        return JobRequest(recipe.id, rig.id, (InputRef(image.sha256, "c1", "hole.png"),), cal.id)


def wait_ended(ctx: Context, job_ids: list[int], poll_s: float = 0.002) -> None:
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        with ctx.db.session() as s:
            open_jobs = s.scalar(
                select(func.count()).where(Job.id.in_(job_ids), Job.status.not_in(FINAL))
            )
        if not open_jobs:
            return
        time.sleep(poll_s)
    raise RuntimeError(f"jobs still open after 10 minutes: {job_ids}")


@dataclass
class Backend:
    """One deployment under test, on its own database so no other backend takes its jobs."""

    name: str
    ctx: Context
    dispatcher: Dispatcher
    job: JobRequest
    jobs_per_min: list[float] = field(default_factory=list)
    overhead_ms: list[float] = field(default_factory=list)
    run_ms: list[float] = field(default_factory=list)

    def submit(self) -> int:
        return submit_job(self.ctx.db, self.job, None, self.dispatcher.submit)[0]

    def rows(self, job_ids: list[int]) -> dict[int, Job]:
        with self.ctx.db.session() as s:
            rows = {j.id: j for j in s.scalars(select(Job).where(Job.id.in_(job_ids)))}
        failed = [j.id for j in rows.values() if j.status != "succeeded"]
        if failed:
            raise RuntimeError(f"{self.name}: jobs {failed} did not succeed")
        return rows

    def round(self, n_batch: int, n_single: int) -> None:
        batch = [self.submit() for _ in range(n_batch)]
        wait_ended(self.ctx, batch)
        rows = self.rows(batch)
        span = max(r.finished_at for r in rows.values()) - min(r.created_at for r in rows.values())
        self.jobs_per_min.append(n_batch / span.total_seconds() * 60)
        for _ in range(n_single):
            job_id = self.submit()
            wait_ended(self.ctx, [job_id])
            r = self.rows([job_id])[job_id]
            self.overhead_ms.append((r.started_at - r.created_at).total_seconds() * 1e3)
            self.run_ms.append((r.finished_at - r.started_at).total_seconds() * 1e3)


@contextmanager
def deployment(**settings: object) -> Iterator[tuple[Context, JobRequest]]:
    with tempfile.TemporaryDirectory() as tmp, scratch_database() as url:
        upgrade(url)
        ctx = Context.create(Settings(data_dir=Path(tmp), database_url=url, **settings))
        try:
            yield ctx, hole_job(ctx)
        finally:
            ctx.db.dispose()


@contextmanager
def local_pool(processes: int) -> Iterator[Backend]:
    with deployment(workers=processes) as (ctx, job):
        supervisor = Supervisor(ctx, lambda lost: LocalPoolDispatcher(ctx.settings, lost))
        supervisor.start()
        try:
            yield Backend(f"local pool, {processes} processes", ctx, supervisor.dispatcher, job)
        finally:
            supervisor.stop()


@contextmanager
def celery(processes: int) -> Iterator[Backend]:
    from app.worker.celery_dispatch import CeleryDispatcher

    queue = f"cg-bench-{uuid.uuid4().hex[:8]}"
    with deployment(broker_url=REDIS, celery_queue=queue) as (ctx, job):
        log = ctx.settings.data_dir / "worker.log"
        supervisor = Supervisor(ctx, lambda _lost: CeleryDispatcher(ctx))
        worker = start_worker(ctx.settings, processes, log)
        try:
            dispatcher = supervisor.dispatcher
            wait_until_alive(worker, lambda: list(dispatcher.describe().get("nodes", [])), log)
            supervisor.start()
            noun = "process" if processes == 1 else "processes"
            yield Backend(f"Celery, 1 worker of {processes} {noun}", ctx, dispatcher, job)
        finally:
            stop(worker)
            supervisor.stop()
            forget_queue(REDIS, queue)


def main(quick: bool) -> None:
    rounds, n_batch, n_single = (1, 12, 5) if quick else (3, 40, 10)
    with ExitStack() as stack:
        backends = [
            stack.enter_context(local_pool(2)),
            stack.enter_context(celery(1)),
            stack.enter_context(celery(2)),
        ]
        for b in backends:  # every process has loaded its libraries and opened its connections
            wait_ended(b.ctx, [b.submit() for _ in range(4)])
        # Rounds interleave the backends, so a change in the machine's load hits all alike.
        for _ in range(rounds):
            for b in backends:
                b.round(n_batch, n_single)
    base = backends[0]
    print(
        f"dispatch: circle_gauge on a 640x480 hole, PostgreSQL (Celery: Redis), one machine; "
        f"{rounds} rounds of {n_batch} jobs at once and {n_single} one at a time"
    )
    print(
        f"{'backend':30} {'jobs/min':>9} {'x local':>8} {'dispatch ms':>12} {'p90 ms':>7} "
        f"{'x local':>8} {'job run ms':>11}"
    )
    for b in backends:
        rate, overhead = max(b.jobs_per_min), statistics.median(b.overhead_ms)
        print(
            f"{b.name:30} {rate:9.0f} {rate / max(base.jobs_per_min):8.2f} {overhead:12.2f} "
            f"{statistics.quantiles(b.overhead_ms, n=10)[-1]:7.2f} "
            f"{overhead / statistics.median(base.overhead_ms):8.2f} "
            f"{statistics.median(b.run_ms):11.1f}"
        )
    print(
        "jobs/min: best round, first commit to last end of a batch submitted at once; "
        "dispatch: commit to claim, one job at a time with idle workers (median, 90th pct)"
    )
