"""What a sphere_target recipe names: the artefact (its calibrated sphere centres), the tool
offset to the TCP, identification tolerances and refusal limits; and the features it may put
limits on."""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from annotated_types import Ge, Gt, Interval, Le, MinLen

from measurement.errors import InvalidInput
from measurement.pipelines.base import FeatureSpec
from measurement.spheres.artefact import SphereArtefact

Finite = Annotated[float, Interval(ge=-1e6, le=1e6)]


@dataclass(frozen=True)
class ReferenceSphere:
    """One sphere of the artefact: its id, centre in the artefact frame and diameter (mm), as
    a CMM measured them (GET /api/v1/artefacts/{id} gives them in this form)."""

    id: str
    x: Finite
    y: Finite
    z: Finite
    diameter: Annotated[float, Gt(0), Le(1000)]


@dataclass(frozen=True)
class SphereTargetParams:
    """Recipe parameters.

    spheres: the artefact (3 or more). roles: the cameras, the rig's reference first (the
    rig frame is its). tool_offset_mm, tool_rotation_deg: the TCP in the artefact frame (its
    origin, and its axes turned by these fixed-axis x, y, z angles), as the robot's tool
    definition has it. length_tolerance_mm, diameter_tolerance_mm: how far a measured
    distance between two spheres and a measured diameter may lie from the artefact's and
    still identify them. reference_u_mm: the standard uncertainty of each reference centre
    coordinate (the CMM's). min_spheres: fewer spheres seen make the pose "degraded".
    min_coverage: a view that sees less of a sphere's outline (the image border, another
    sphere in front) does not measure it. max_loop_deg, max_loop_mm: a rig calibration
    whose pairwise loop closure exceeds either is refused. path: a path recipe: its jobs
    are stops of a robot path with the robot's TCP log, and report the path's errors.
    """

    spheres: Annotated[tuple[ReferenceSphere, ...], MinLen(3)]
    roles: Annotated[tuple[str, ...], MinLen(3)] = ("c1", "c2", "c3")
    tool_offset_mm: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    tool_rotation_deg: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    length_tolerance_mm: Annotated[float, Interval(gt=0, le=50)] = 2.0
    diameter_tolerance_mm: Annotated[float, Interval(gt=0, le=50)] = 2.5
    reference_u_mm: Annotated[float, Interval(ge=0, le=5)] = 0.005
    min_spheres: Annotated[int, Ge(3), Le(1000)] = 6
    min_coverage: Annotated[float, Interval(gt=0, le=1)] = 0.75
    max_loop_deg: Annotated[float, Gt(0)] = 0.1
    max_loop_mm: Annotated[float, Gt(0)] = 1.0
    path: bool = False

    def __post_init__(self) -> None:
        if len(set(self.roles)) != len(self.roles):
            raise InvalidInput("roles must name different cameras")
        self.artefact  # noqa: B018 (validates the spheres: unique ids, not collinear)

    @property
    def artefact(self) -> SphereArtefact:
        s = self.spheres
        return SphereArtefact(
            tuple(x.id for x in s),
            np.array([[x.x, x.y, x.z] for x in s]),
            np.array([x.diameter for x in s]),
        )


POSE_FEATURES = {
    "tcp_x": FeatureSpec("mm", "the TCP, X in the rig frame (the reference camera's)"),
    "tcp_y": FeatureSpec("mm", "the TCP, Y in the rig frame"),
    "tcp_z": FeatureSpec("mm", "the TCP, Z in the rig frame (along the reference camera)"),
    "tcp_rx": FeatureSpec("deg", "the TCP's orientation: fixed-axis angle about X (applied first)"),
    "tcp_ry": FeatureSpec("deg", "the TCP's orientation: fixed-axis angle about Y"),
    "tcp_rz": FeatureSpec("deg", "the TCP's orientation: fixed-axis angle about Z (last)"),
    "spheres_used": FeatureSpec("", "how many spheres the pose was fitted to"),
    "fit_rms": FeatureSpec(
        "mm", "RMS distance of the measured centres from the fitted artefact's", natural_zero=True
    ),
    "length_error_rms": FeatureSpec(
        "mm", "RMS of the sphere-to-sphere distances less the artefact's", natural_zero=True
    ),
    "length_error_max": FeatureSpec(
        "mm", "largest sphere-to-sphere distance error (absolute)", natural_zero=True
    ),
}
PATH_FEATURES = {
    "path.alignment_rms": FeatureSpec(
        "mm", "RMS position error left after the robot's base frame was fitted", True
    ),
    "path.position_error_max": FeatureSpec("mm", "largest stop's position error", True),
    "path.orientation_error_max": FeatureSpec("deg", "largest stop's orientation error", True),
    "iso9283.AP_p": FeatureSpec("mm", "ISO 9283 position accuracy, worst commanded pose", True),
    "iso9283.RP_l": FeatureSpec("mm", "ISO 9283 position repeatability, worst pose", True),
    "iso9283.AP_orientation": FeatureSpec(
        "deg", "ISO 9283 orientation accuracy (largest of AP_a, AP_b, AP_c)", True
    ),
    "iso9283.RP_orientation": FeatureSpec(
        "deg", "ISO 9283 orientation repeatability (largest of RP_a, RP_b, RP_c)", True
    ),
}
SPHERE_FEATURE = FeatureSpec(
    "mm", "sphere <id>: distance of its measured centre from the fitted artefact's", True
)


def features_of(params: SphereTargetParams) -> Mapping[str, FeatureSpec]:
    """The pose's features, each sphere's residual and, for a path, the path's."""
    spheres = {f"sphere_{s.id}.residual": SPHERE_FEATURE for s in params.spheres}
    return {**POSE_FEATURES, **spheres, **(PATH_FEATURES if params.path else {})}
