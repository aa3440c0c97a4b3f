"""Pipelines that exist only for tests of the job machinery: a slow, crashing or failing
one, a spot tracker written against the pipeline contract as a plant's own would be, and
one that reads a robot log (a non-image input)."""

import io
import itertools
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from annotated_types import Ge, Le

from measurement.camera import Calibration
from measurement.errors import InvalidInput, PatternNotFound
from measurement.images import to_grey
from measurement.pipelines.base import (
    Column,
    DataFile,
    FeatureSpec,
    FileSlot,
    InputFile,
    InputImage,
    MeasuredFeature,
    MeasuredVector,
    Needs,
    Pipeline,
    PipelineResult,
    ResultSection,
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
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    for i in range(params.steps):
        progress(i / params.steps, f"step {i}")
        time.sleep(params.seconds / params.steps)
    if params.crash:
        os._exit(3)  # a segfault-like death of the worker process
    if params.fail:
        raise RuntimeError("deliberate failure")
    grey = to_grey(images[0].pixels())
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
        features_of=lambda _params: {"mean_grey": FeatureSpec("grey", "Mean grey level")},
        needs=Needs(calibration=frozenset()),
    )
)


@dataclass(frozen=True)
class SpotParams:
    threshold: Annotated[int, Ge(0), Le(65535)] = 128


SPOT_FEATURES = {
    "frames": FeatureSpec("count", "frames tracked"),
    "speed": FeatureSpec("px/s", "mean speed of the spot (needs timestamps)"),
}


def _centroid(image: InputImage, threshold: int) -> tuple[np.ndarray, np.ndarray]:
    """The bright spot's centre (x, y) px and its 2 x 2 covariance (spread over count)."""
    grey = to_grey(image.pixels())
    ys, xs = np.nonzero(grey > threshold)
    if len(xs) < 3:
        raise PatternNotFound(f"no spot brighter than {threshold} in '{image.name}'")
    pts = np.column_stack([xs, ys]).astype(np.float64)
    return pts.mean(axis=0), np.cov(pts.T) / len(pts)


def track_spot(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: SpotParams,
    progress: Progress,
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    """A bright spot's track over a time sequence: one frame decoded at a time."""
    frames = sorted(images, key=lambda i: i.group or 0)
    track = []
    for k, image in enumerate(frames):
        progress(k / len(frames), f"frame {image.group}")
        centre, cov = _centroid(image, params.threshold)
        track.append((image.group or 0, image.timestamp_s, centre, cov))
    features = [MeasuredFeature("frames", float(len(track)), "count", None)]
    for group, t, centre, _ in track:
        details: dict[str, float | str] = {"y_px": float(centre[1])}
        if t is not None:
            details["timestamp_s"] = t
        features.append(
            MeasuredFeature(f"frame_{group}.x_px", float(centre[0]), "px", None, details)
        )
    times = [t for _, t, _, _ in track]
    if any(t is None for t in times):
        features.append(MeasuredFeature.missing("speed", "px/s", "the images carry no timestamps"))
    elif max(times) == min(times):
        features.append(MeasuredFeature.missing("speed", "px/s", "every image has the same time"))
    else:
        path = sum(float(np.linalg.norm(b[2] - a[2])) for a, b in itertools.pairwise(track))
        features.append(MeasuredFeature("speed", path / (times[-1] - times[0]), "px/s", None))
    csv = io.StringIO()
    csv.write("group,timestamp_s,x_px,y_px\n")
    for group, t, centre, _ in track:
        csv.write(f"{group},{'' if t is None else t},{centre[0]:.4f},{centre[1]:.4f}\n")
    first = track[0]
    return PipelineResult(
        features=tuple(features),
        vectors=(
            MeasuredVector("spot.start", ("x", "y"), ("px", "px"), first[2], first[3], "image"),
        ),
        files=(DataFile("trajectory.csv", "text/csv", csv.getvalue().encode()),),
    )


def spot_features(params: SpotParams) -> Mapping[str, FeatureSpec]:
    return SPOT_FEATURES


register(
    Pipeline(
        name="test_spot_track",
        version="0.1",
        summary="Tracks a bright spot over a time sequence (tests only).",
        params_type=SpotParams,
        run=track_spot,
        features=SPOT_FEATURES,
        features_of=spot_features,
        needs=Needs(calibration=frozenset(), grouping="sequence", images=(2, 3600)),
        sections=(
            ResultSection(
                "frames",
                "Frames",
                "table",
                r"^frame_(\d+)\.x_px$",
                "Frame",
                (
                    Column("x px", ("measured",), "number", 2),
                    Column("y px", ("y_px",), "number", 2),
                    Column("Time s", ("timestamp_s",), "number", 3),
                ),
            ),
            ResultSection("start", "Where the spot started", "vectors", r"^spot\."),
        ),
    )
)


@dataclass(frozen=True)
class RobotLogParams:
    pass


LOG_HEADER = "t,x,y,z"
LOG_FEATURES = {
    "log_rows": FeatureSpec("count", "poses in the robot log"),
    "path_mm": FeatureSpec("mm", "length of the logged TCP path"),
}


def log_rows(content: bytes) -> np.ndarray:
    """A robot log's poses (N, 4): the header t,x,y,z, then four numbers a line."""
    try:
        lines = content.decode().splitlines()
    except UnicodeDecodeError:
        raise InvalidInput("the robot log is not UTF-8 text") from None
    if not lines or lines[0].strip() != LOG_HEADER:
        raise InvalidInput(f"the robot log's first line must be the header {LOG_HEADER}")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        try:
            row = [float(v) for v in line.split(",")]
        except ValueError:
            row = []
        if len(row) != 4:
            raise InvalidInput(f"robot log line {n}: four numbers {LOG_HEADER} expected")
        rows.append(row)
    return np.array(rows, np.float64).reshape(-1, 4)


def check_log(content: bytes) -> None:
    log_rows(content)


def replay_log(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: RobotLogParams,
    progress: Progress,
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    """The robot log's pose count and path length (the bytes reached the pipeline), or why
    not measured without a log."""
    log = next((f for f in files if f.kind == "robot_log"), None)
    if log is None:
        reason = "the job has no robot log"
        return PipelineResult(
            features=tuple(
                MeasuredFeature.missing(k, v.unit, reason) for k, v in LOG_FEATURES.items()
            )
        )
    rows = log_rows(log.content())
    path = float(np.linalg.norm(np.diff(rows[:, 1:], axis=0), axis=1).sum())
    return PipelineResult(
        features=(
            MeasuredFeature("log_rows", float(len(rows)), "count", None, {"file": log.name}),
            MeasuredFeature("path_mm", path, "mm", None),
        )
    )


register(
    Pipeline(
        name="test_robot_log",
        version="0.1",
        summary="Reads a robot's TCP log beside its image (tests only).",
        params_type=RobotLogParams,
        run=replay_log,
        features=LOG_FEATURES,
        features_of=lambda _params: LOG_FEATURES,
        needs=Needs(
            calibration=frozenset(),
            files=(
                FileSlot(
                    "robot_log",
                    f"The robot's TCP log (CSV: {LOG_HEADER})",
                    check=check_log,
                    max_bytes=10_000,
                ),
            ),
        ),
    )
)
