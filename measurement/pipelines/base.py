"""What every pipeline takes and returns, and the registry the service looks pipelines up in."""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from measurement.camera import Calibration, CameraIntrinsics
from measurement.errors import InvalidInput
from measurement.progress import Progress
from measurement.scene import Scene3D


@dataclass(frozen=True)
class InputImage:
    """One decoded frame. pixels: (H, W) or (H, W, 3) BGR, uint8 or uint16."""

    role: str
    name: str
    pixels: np.ndarray
    station: int | None = None


def check_image_size(image: InputImage, grey: np.ndarray, camera: CameraIntrinsics) -> None:
    """InvalidInput unless the frame ``grey`` (H, W) has the size its camera was calibrated at."""
    if grey.shape != (camera.height, camera.width):
        raise InvalidInput(
            f"image '{image.name}' is {grey.shape[1]}x{grey.shape[0]} but camera "
            f"'{image.role}' is calibrated at {camera.width}x{camera.height}"
        )


@dataclass(frozen=True)
class FeatureSpec:
    """A feature a pipeline can measure, for recipes to put a nominal and tolerance on."""

    unit: str
    description: str


@dataclass(frozen=True)
class MeasuredFeature:
    """A measured value with its standard uncertainty (k = 1), same unit. A feature the
    pipeline could not measure (and says why) has value NaN and the reason in
    details["not_measured"]: the job stores it without a value, failed. natural_zero: a form
    or position error, zero at best (a tolerance's lower limit of 0 is then no limit)."""

    name: str
    value: float
    unit: str
    uncertainty: float | None
    details: Mapping[str, float | str] = field(default_factory=dict)
    natural_zero: bool = False


@dataclass(frozen=True)
class Overlay:
    """An annotated picture for people: (H, W, 3) uint8 BGR."""

    name: str
    image: np.ndarray


@dataclass(frozen=True)
class PipelineResult:
    features: tuple[MeasuredFeature, ...]
    overlays: tuple[Overlay, ...] = ()
    stage_ms: Mapping[str, float] = field(default_factory=dict)
    scene: Scene3D | None = None


CalibrationPart = Literal["intrinsics", "reference_plane", "camera_poses"]
Grouping = Literal["frames", "stations", "sequence"]


@dataclass(frozen=True)
class Needs:
    """What a pipeline takes, checked when a job is submitted, before any job exists.

    cameras: how many cameras its images come from; calibration: the parts of the rig's
    calibration it reads, for each of those cameras (none: it runs uncalibrated;
    camera_poses: the cameras' poses in the rig); grouping: how several images of one
    camera relate (frames of one still view, stacked; stations of a moving part, each image
    carrying its station; a time sequence); images: the accepted count, all cameras together.
    """

    cameras: int = 1
    calibration: frozenset[CalibrationPart] = frozenset({"intrinsics"})
    grouping: Grouping = "frames"
    images: tuple[int, int] = (1, 1)

    def __post_init__(self) -> None:
        lo, hi = self.images
        if not (self.cameras >= 1 and self.cameras <= lo <= hi):
            raise ValueError(f"needs {self.cameras} cameras and {lo}..{hi} images: inconsistent")
        if "camera_poses" in self.calibration and self.cameras < 2:
            raise ValueError("camera poses need at least two cameras")

    def calibration_gaps(self, calibration: Calibration, roles: Sequence[str]) -> list[str]:
        """What ``calibration`` lacks for images of the cameras ``roles``, in words a person
        can act on (empty: nothing)."""
        gaps = []
        for role in roles:
            if role not in calibration.cameras:
                gaps.append(f"camera '{role}' is not in the calibration")
                continue
            if "reference_plane" in self.calibration and role not in calibration.reference_planes:
                gaps.append(
                    f"no reference plane for camera '{role}' (a reference_plane calibration "
                    "gives it)"
                )
            if "camera_poses" in self.calibration:
                try:
                    calibration.pose(role)
                except InvalidInput:
                    gaps.append(
                        f"no pose for camera '{role}' in the rig (a stereo or multi "
                        "calibration gives it)"
                    )
        return gaps


@dataclass(frozen=True)
class Pipeline:
    """A registered pipeline.

    params_type is a dataclass whose fields are the recipe parameters (validated at the API
    edge); run(images, calibration, params, progress) does the work; ``needs`` says what it
    takes. ``features`` lists what the pipeline can measure; where the recipe's parameters
    name the features (planar_gauge), ``features_of(params)`` gives the names a recipe may
    put tolerances on.
    """

    name: str
    version: str
    summary: str
    params_type: type
    run: Callable[[Sequence[InputImage], Calibration | None, Any, Progress], PipelineResult]
    features: Mapping[str, FeatureSpec]
    needs: Needs = Needs()
    features_of: Callable[[Any], Mapping[str, FeatureSpec]] | None = None

    def features_for(self, params: Any) -> Mapping[str, FeatureSpec]:
        return self.features if self.features_of is None else self.features_of(params)


_REGISTRY: dict[str, Pipeline] = {}


def register(pipeline: Pipeline) -> Pipeline:
    if pipeline.name in _REGISTRY:
        raise ValueError(f"pipeline {pipeline.name!r} registered twice")
    _REGISTRY[pipeline.name] = pipeline
    return pipeline


def get_pipeline(name: str) -> Pipeline:
    if name not in _REGISTRY:
        known = ", ".join(sorted(_REGISTRY)) or "none"
        raise InvalidInput(f"unknown pipeline '{name}' (known pipelines: {known})")
    return _REGISTRY[name]


def all_pipelines() -> list[Pipeline]:
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]
