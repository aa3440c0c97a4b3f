"""What a flange_pose recipe names: the ring's colour, the method, the refusal limits and the
approach trajectory's smoothing; and the features it may put limits on."""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Literal

from annotated_types import Ge, Gt, Interval, Le

from measurement.errors import InvalidInput
from measurement.flange.segment import HsvRange
from measurement.pipelines.base import FeatureSpec

Hue = Annotated[int, Ge(0), Le(179)]
Level = Annotated[int, Ge(0), Le(255)]


@dataclass(frozen=True)
class FlangePoseParams:
    """Recipe parameters.

    hsv_lower, hsv_upper: the ring's colour in OpenCV's HSV (hue 0-179, saturation and
    value 0-255; a lower hue above the upper wraps through red), as
    POST /pipelines/flange_pose/propose-thresholds proposes them. roles: the two cameras,
    the rig's reference first (the rig frame is that camera's). method: "circle_3d" (the
    ring as a 3D circle fitted to both views' subpixel edges) or "paper" (paper 002: SGBM,
    a RANSAC plane through the contour's points, the centroid's ray); cross_check: run the
    other method too and report how far the two disagree. max_ellipse_rms_px: a contour
    whose edge points scatter more about their ellipse is refused (dirt, glare, a damaged
    ring). max_fit_ratio: the 3D circle may fit the edges at most this many times worse
    than each view's own ellipses (more: the views disagree on the ring's pose, a
    calibration that no longer holds). disparities: the paper method's SGBM search range
    (px). accel_mm_s2, angular_accel_deg_s2: how briskly an approach may change speed, for
    the smoothed trajectory of a sequence (frames without a time are taken 1 s apart).
    """

    hsv_lower: tuple[Hue, Level, Level]
    hsv_upper: tuple[Hue, Level, Level]
    roles: tuple[str, str] = ("left", "right")
    method: Literal["circle_3d", "paper"] = "circle_3d"
    cross_check: bool = True
    max_ellipse_rms_px: Annotated[float, Interval(gt=0, le=20)] = 0.5
    max_fit_ratio: Annotated[float, Interval(ge=1, le=100)] = 2.0
    disparities: Annotated[int, Interval(ge=16, le=512)] = 96
    accel_mm_s2: Annotated[float, Gt(0)] = 50.0
    angular_accel_deg_s2: Annotated[float, Gt(0)] = 5.0

    def __post_init__(self) -> None:
        if self.roles[0] == self.roles[1]:
            raise InvalidInput("roles must name two different cameras")
        if self.hsv_lower[1] > self.hsv_upper[1] or self.hsv_lower[2] > self.hsv_upper[2]:
            raise InvalidInput("hsv_lower's saturation and value must not exceed hsv_upper's")

    @property
    def colours(self) -> HsvRange:
        return HsvRange(self.hsv_lower, self.hsv_upper)


POSE_FEATURES = {
    "centre_x": FeatureSpec("mm", "the ring's centre, X in the rig frame (reference camera)"),
    "centre_y": FeatureSpec("mm", "the ring's centre, Y in the rig frame"),
    "centre_z": FeatureSpec("mm", "the ring's centre, Z (along the reference camera's axis)"),
    "range": FeatureSpec("mm", "distance from the reference camera's centre to the ring's"),
    "normal_tilt": FeatureSpec(
        "deg", "angle between the ring's normal and the reference camera's axis", natural_zero=True
    ),
    "normal_angle_x": FeatureSpec(
        "deg", "the normal's turn about the rig's X axis (asin of its Y component)"
    ),
    "normal_angle_y": FeatureSpec(
        "deg", "the normal's turn about the rig's Y axis (atan2(-n_x, -n_z))"
    ),
    "diameter": FeatureSpec("mm", "the ring's outer diameter"),
    "inner_diameter": FeatureSpec("mm", "the ring's inner diameter"),
}
CROSS_CHECK_FEATURES = {
    "methods.centre_disagreement": FeatureSpec(
        "mm", "distance between the two methods' centres", natural_zero=True
    ),
    "methods.normal_disagreement": FeatureSpec(
        "deg", "angle between the two methods' normals", natural_zero=True
    ),
}


def features_of(params: FlangePoseParams) -> Mapping[str, FeatureSpec]:
    """The pose's features (of the last frame of a sequence, smoothed along it) and, with a
    cross-check, the methods' disagreement; the paper method measures no diameters."""
    out = dict(POSE_FEATURES)
    if params.method == "paper":
        del out["diameter"], out["inner_diameter"]
    if params.cross_check:
        out.update(CROSS_CHECK_FEATURES)
    return out
