"""Demo data for a first look: a one-camera rig, its calibration, a recipe and three jobs.

The images come from the synthetic renderer, so every measured value has an exact truth. The
calibration is imported from the renderer's camera and plane (the calibration pipeline
computes one from rendered boards instead).
"""

import io
import logging

import cv2
import numpy as np
from sqlalchemy import select

from app.context import Context
from app.db.models import Rig
from app.services import calibrations, recipes, rigs
from app.services.jobs import InputRef, JobRequest, create_job
from app.services.uploads import record_image, store_image_file
from measurement.camera import Calibration
from measurement.synthetic.plane_disk import demo_scene, render_plane_disk

log = logging.getLogger(__name__)
RIG = "demo-cell"
# (file name, true diameter in mm): the last hole is out of tolerance.
HOLES = (("hole-a.png", 16.00), ("hole-b.png", 16.02), ("hole-c.png", 16.30))


def seed_demo(ctx: Context) -> list[int]:
    """Create the demo data unless the rig exists already; returns the new job ids."""
    with ctx.db.session() as s:
        if s.scalar(select(Rig.id).where(Rig.name == RIG)) is not None:
            return []
    scene = demo_scene()
    cam = scene.camera
    stored = []
    for i, (name, diameter) in enumerate(HOLES):
        hole = demo_scene(centre_mm=(1.0 * i, -0.5 * i), radius_mm=diameter / 2)
        pixels = render_plane_disk(hole, np.random.default_rng(i))
        ok, png = cv2.imencode(".png", pixels)
        if not ok:
            raise RuntimeError("PNG encoding failed")
        stored.append(store_image_file(ctx.blobs, ctx.settings, io.BytesIO(png.tobytes()), name))
    with ctx.db.transaction() as s:
        rig = rigs.create_rig(
            s,
            name=RIG,
            description="Synthetic single-camera cell, 250 mm above the plate",
            cameras=[
                {
                    "role": "c1",
                    "width": cam.width,
                    "height": cam.height,
                    "model": "synthetic 640x480",
                    "pixel_pitch_um": 3.45,
                }
            ],
        )
        cal = calibrations.import_calibration(
            s,
            rig_id=rig.id,
            name="demo: renderer truth",
            mode="reference_plane",
            camera_model="pinhole",
            target={"kind": "unknown", "thickness_mm": 0.0},
            result=calibrations.from_measurement(Calibration({"c1": cam}, {"c1": scene.plane})),
            activate=True,
        )
        recipe = recipes.create_recipe(
            s,
            name="demo-hole-16mm",
            pipeline="circle_gauge",
            params={"polarity": "dark_on_light"},
            features=[
                {"name": "diameter", "nominal": 16.0, "lower_tol": -0.05, "upper_tol": 0.05},
                {"name": "roundness", "nominal": 0.0, "lower_tol": 0.0, "upper_tol": 0.05},
            ],
            description="A 16 mm hole, diameter to +-0.05 mm",
        )
        job_ids = []
        for i, img in enumerate(stored):
            record_image(s, img)
            job = create_job(
                s,
                JobRequest(
                    recipe_id=recipe.id,
                    rig_id=rig.id,
                    calibration_id=cal.id,
                    inputs=(InputRef(img.sha256, "c1", img.filename),),
                    requester="demo",
                    part_serial=f"DEMO-{i + 1:03d}",
                    lot="demo",
                ),
                idempotency_key=None,
            )
            job_ids.append(job.id)
    log.info("demo data created: rig %s, recipe %s, jobs %s", rig.id, recipe.id, job_ids)
    return job_ids
