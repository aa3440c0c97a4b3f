"""Pipelines that exist only for tests of the job machinery (slow, crashing, failing)."""

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from measurement.camera import Calibration
from measurement.images import to_grey
from measurement.pipelines.base import (
    FeatureSpec,
    InputImage,
    MeasuredFeature,
    Needs,
    Pipeline,
    PipelineResult,
    register,
)
from measurement.progress import Progress


@dataclass(frozen=True)
class SleepyParams:
    seconds: float = 1.0
    steps: int = 10
    crash: bool = False
    fail: bool = False
    nan: bool = False


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: SleepyParams,
    progress: Progress,
) -> PipelineResult:
    for i in range(params.steps):
        progress(i / params.steps, f"step {i}")
        time.sleep(params.seconds / params.steps)
    if params.crash:
        os._exit(3)  # a segfault-like death of the worker process
    if params.fail:
        raise RuntimeError("deliberate failure")
    grey = to_grey(images[0].pixels)
    return PipelineResult(
        features=(
            MeasuredFeature(
                "mean_grey",
                np.nan if params.nan else float(grey.mean()),
                "grey",
                float(grey.std() / np.sqrt(grey.size)),
            ),
        ),
        stage_ms={"sleep": params.seconds * 1e3},
    )


register(
    Pipeline(
        name="test_sleepy",
        version="0.1",
        summary="Sleeps, then reports the mean grey level (tests only).",
        params_type=SleepyParams,
        run=run,
        features={"mean_grey": FeatureSpec("grey", "Mean grey level")},
        needs=Needs(calibration=frozenset()),
    )
)
