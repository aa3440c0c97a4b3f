"""circle_gauge on rendered disks with exact truth (renderer: measurement.synthetic)."""

import dataclasses

import numpy as np
import pytest

from measurement.camera import Calibration
from measurement.errors import InvalidInput, PatternNotFound
from measurement.pipelines import get_pipeline
from measurement.pipelines.base import InputImage
from measurement.pipelines.circle_gauge import CircleGaugeParams
from measurement.synthetic.plane_disk import demo_scene, render_plane_disk

PIPE = get_pipeline("circle_gauge")


def measure(image: np.ndarray, scene, params: CircleGaugeParams | None = None) -> dict:  # type: ignore[no-untyped-def]
    cal = Calibration({"c1": scene.camera}, {"c1": scene.plane})
    stages: list[str] = []
    res = PIPE.run(
        [InputImage.of("c1", "x.png", image)],
        cal,
        params or CircleGaugeParams(),
        lambda f, s: stages.append(s),
    )
    assert stages[-1] == "done"
    return {f.name: f for f in res.features}


def test_accuracy_and_honest_uncertainty_over_seeds() -> None:
    """20 random disks (5-12 mm radius, 0.23 mm/px, noise 2, blur 1 px)."""
    errs, us = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        centre, radius = (rng.uniform(-8, 8), rng.uniform(-6, 6)), rng.uniform(5, 12)
        scene = demo_scene(centre, radius)
        f = measure(render_plane_disk(scene, rng), scene)
        errs.append(
            [
                f["centre_x"].value - centre[0],
                f["centre_y"].value - centre[1],
                f["diameter"].value - 2 * radius,
            ]
        )
        us.append([f["centre_x"].uncertainty, f["centre_y"].uncertainty, f["diameter"].uncertainty])
    errs, us = np.array(errs), np.array(us)
    rms = np.sqrt((errs**2).mean(axis=0))
    assert np.all(rms[:2] < 0.0015), rms  # mm; ~0.006 px
    assert rms[2] < 0.003, rms
    assert abs(errs[:, 2].mean()) < 0.0015  # blur-curvature bias corrected
    # the centre's stated uncertainty matches the scatter (neither 2x too small nor too large)
    ratio = rms[:2] / np.median(us[:, :2], axis=0)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_light_disk_on_dark_and_16_bit() -> None:
    scene = dataclasses.replace(
        demo_scene((2.0, 1.0), 6.0),
        disk_level=3000.0,
        background_level=500.0,
        noise_sigma=20.0,
        bit_depth=16,
    )
    image = render_plane_disk(scene, np.random.default_rng(7))
    assert image.dtype == np.uint16
    f = measure(image, scene, CircleGaugeParams(polarity="light_on_dark"))
    assert abs(f["diameter"].value - 12.0) < 0.005


def test_roi_restricts_the_search() -> None:
    scene = demo_scene((0.0, 0.0), 8.0)
    image = render_plane_disk(scene, np.random.default_rng(8))
    with pytest.raises(PatternNotFound, match="no circular feature"):
        measure(image, scene, CircleGaugeParams(roi_px=(0, 0, 100, 100)))
    f = measure(image, scene, CircleGaugeParams(roi_px=(200, 120, 250, 250)))
    assert abs(f["diameter"].value - 16.0) < 0.005


def test_wrong_image_size_is_explained() -> None:
    scene = demo_scene()
    with pytest.raises(InvalidInput, match="calibrated at 640x480"):
        measure(np.zeros((100, 100), np.uint8), scene)
