"""circle_gauge: diameter, centre and roundness of one circular feature on a measuring plane.

Stages: coarse blob (Otsu threshold, contour, ellipse) -> radial intensity profiles -> logistic
edge fit per ray -> blur-curvature correction -> back-projection onto the calibrated reference
plane -> geometric circle fit in millimetres -> features with standard uncertainties.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

import cv2
import numpy as np
from annotated_types import Ge, Gt, Interval

from measurement.camera import (
    Calibration,
    CameraIntrinsics,
    PlanePose,
    image_to_plane,
    plane_to_image,
)
from measurement.edges import CoarseEllipse, locate_rim
from measurement.errors import InvalidInput, PatternNotFound
from measurement.gauging import (
    Circle,
    DimensionKind,
    dimension,
    fit_edge,
    fit_uncertainty,
    form_error,
)
from measurement.images import to_display_bgr, to_grey
from measurement.pipelines.base import (
    FeatureSpec,
    InputFile,
    InputImage,
    MeasuredFeature,
    Needs,
    Overlay,
    Pipeline,
    PipelineResult,
    check_image_size,
    register,
)
from measurement.progress import Progress, StageClock
from measurement.uncertainty import calibration_uncertainty

ROUNDNESS_CUTOFF_UPR = 50  # ISO 12181-2's Gaussian filter for the roundness


@dataclass(frozen=True)
class CircleGaugeParams:
    """Recipe parameters.

    roi_px: (x, y, width, height) search window in pixels, or None for the whole image.
    polarity: which side is dark, or "auto" to take the most circular blob of either.
    min_radius_px / max_radius_px: accepted size of the feature's image.
    profile_half_length_px: each edge profile spans +-this many pixels around the coarse rim.
    """

    roi_px: (
        tuple[
            Annotated[int, Ge(0)],
            Annotated[int, Ge(0)],
            Annotated[int, Ge(8)],
            Annotated[int, Ge(8)],
        ]
        | None
    ) = None
    polarity: Literal["auto", "dark_on_light", "light_on_dark"] = "auto"
    min_radius_px: Annotated[float, Gt(0)] = 5.0
    max_radius_px: Annotated[float, Gt(0)] = 5000.0
    profile_half_length_px: Annotated[int, Interval(ge=3, le=50)] = 8

    def __post_init__(self) -> None:
        if not self.min_radius_px < self.max_radius_px:
            raise InvalidInput("min_radius_px must be smaller than max_radius_px")


def find_coarse_circle(grey: np.ndarray, params: CircleGaugeParams) -> CoarseEllipse:
    """The most circular blob of the accepted size that does not touch the window border."""
    g8 = cv2.normalize(grey, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    _, dark = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    masks = {"dark_on_light": dark, "light_on_dark": cv2.bitwise_not(dark)}
    if params.polarity != "auto":
        masks = {params.polarity: masks[params.polarity]}
    h, w = grey.shape
    best: tuple[float, np.ndarray] | None = None
    for mask in masks.values():
        contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        for c in contours:
            if len(c) < 12:
                continue
            x, y, cw, ch = cv2.boundingRect(c)
            if x <= 1 or y <= 1 or x + cw >= w - 1 or y + ch >= h - 1:
                continue
            area = cv2.contourArea(c)
            r = np.sqrt(area / np.pi)
            if not params.min_radius_px <= r <= params.max_radius_px:
                continue
            circularity = 4 * np.pi * area / cv2.arcLength(c, True) ** 2
            if circularity > 0.75 and (best is None or area > best[0]):
                best = (area, c)
    if best is None:
        raise PatternNotFound(
            "no circular feature found: check the ROI, the polarity and the radius limits "
            f"({params.min_radius_px}-{params.max_radius_px} px)"
        )
    (cx, cy), (d1, d2), angle = cv2.fitEllipse(best[1])
    return CoarseEllipse(np.array([cx, cy]), d1 / 2, d2 / 2, np.deg2rad(angle))


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: CircleGaugeParams,
    progress: Progress,
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    if len(images) != 1:
        raise InvalidInput(f"circle_gauge measures one image, got {len(images)}")
    if calibration is None:
        raise InvalidInput("circle_gauge needs a calibration with a reference plane")
    image = images[0]
    camera = calibration.camera(image.role)
    plane = calibration.reference_plane(image.role)
    grey_full = to_grey(image.pixels())
    check_image_size(image, grey_full, camera)
    x0, y0 = 0, 0
    grey = grey_full
    if params.roi_px is not None:
        x0, y0, rw, rh = params.roi_px
        grey = grey_full[y0 : y0 + rh, x0 : x0 + rw]
        if grey.shape[0] < 8 or grey.shape[1] < 8:
            raise InvalidInput("roi_px lies outside the image")

    clock = StageClock(progress, ["coarse", "edges", "fit", "uncertainty", "overlay"])
    with clock.stage("coarse"):
        coarse = find_coarse_circle(grey, params)
    with clock.stage("edges"):
        rim_px, valid = locate_rim(grey, coarse, params.profile_half_length_px)
        rim_px = rim_px + np.array([x0, y0], dtype=np.float64)
        if valid.sum() < 0.5 * len(valid):
            raise PatternNotFound(
                f"only {valid.sum()} of {len(valid)} rim profiles show a clean edge: "
                "is the feature in focus and fully inside the ROI?"
            )
    with clock.stage("fit"):
        fit, inliers = fit_edge(image_to_plane(rim_px[valid], camera, plane), "circle")
    kinds: tuple[DimensionKind, ...] = ("diameter", "centre_x", "centre_y", "roundness")

    def evaluate(cam: CameraIntrinsics, measuring: PlanePose) -> np.ndarray:
        refit, _ = fit_edge(image_to_plane(rim_px[valid][inliers], cam, measuring), "circle")
        return np.array([dimension(k, [refit]) for k in kinds])

    with clock.stage("uncertainty"):
        u_cal, with_cov = calibration_uncertainty(evaluate, camera, plane, 0.0)
    with clock.stage("overlay"):
        overlay = draw_overlay(grey_full, params, rim_px[valid], inliers, fit, calibration, image)
    progress(1.0, "done")

    details = {
        "edge_points": float(inliers.sum()),
        "rejected_points": float(len(valid) - inliers.sum()),
        "residual_rms_mm": float(np.sqrt(np.mean(fit.residuals**2))),
        "uncertainty_scope": "edge fit and calibration covariance"
        if with_cov
        else "edge fit only (the calibration carries no covariance)",
    }
    points = image_to_plane(rim_px[valid][inliers], camera, plane)
    form = form_error(fit, points, ROUNDNESS_CUTOFF_UPR)
    features = []
    for k, uc in zip(kinds, u_cal, strict=True):
        value, u_fit = dimension(k, [fit]), fit_uncertainty(k, [fit])
        extra: dict[str, float | str] = {}
        if k == "roundness":  # through ISO 12181-2's filter, the noise's share off
            value, u_fit = form.value, form.uncertainty
            extra = {"form_filtered_pv": form.filtered_pv, "form_noise_pv": form.noise_pv}
        features.append(
            MeasuredFeature(
                k,
                value,
                "mm",
                float(np.hypot(u_fit, uc)),
                {**details, **extra, "u_fit": u_fit, "u_calibration": float(uc)},
                natural_zero=k == "roundness",
            )
        )
    return PipelineResult(features=tuple(features), overlays=(overlay,), stage_ms=clock.ms)


def draw_overlay(
    grey: np.ndarray,
    params: CircleGaugeParams,
    rim_px: np.ndarray,
    inliers: np.ndarray,
    fit: Circle,
    calibration: Calibration,
    image: InputImage,
) -> Overlay:
    """ROI (blue), edge points used (green) and rejected (red), fitted circle (yellow)."""
    canvas = to_display_bgr(grey)
    if params.roi_px is not None:
        x, y, w, h = params.roi_px
        cv2.rectangle(canvas, (x, y), (x + w, y + h), (255, 128, 0), 1)
    h, w = grey.shape
    xs = np.clip(np.round(rim_px[:, 0]).astype(int), 0, w - 1)
    ys = np.clip(np.round(rim_px[:, 1]).astype(int), 0, h - 1)
    canvas[ys[inliers], xs[inliers]] = (0, 200, 0)
    canvas[ys[~inliers], xs[~inliers]] = (0, 0, 255)
    t = np.linspace(0, 2 * np.pi, 720)
    circle_mm = fit.centre + fit.radius * np.column_stack([np.cos(t), np.sin(t)])
    camera, plane = calibration.camera(image.role), calibration.reference_plane(image.role)
    outline = plane_to_image(circle_mm, camera, plane)
    shift = 4
    pts = np.round(outline * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(canvas, [pts], True, (0, 220, 255), 1, cv2.LINE_AA, shift)
    centre = plane_to_image(fit.centre[None, :], camera, plane)[0]
    cx, cy = round(float(centre[0])), round(float(centre[1]))
    cv2.drawMarker(canvas, (cx, cy), (0, 220, 255), cv2.MARKER_CROSS, 12, 1)
    return Overlay(name="circle_overlay.png", image=canvas)


FEATURES = {
    "diameter": FeatureSpec("mm", "Diameter of the fitted circle on the measuring plane"),
    "centre_x": FeatureSpec("mm", "Circle centre X in the reference-plane frame"),
    "centre_y": FeatureSpec("mm", "Circle centre Y in the reference-plane frame"),
    "roundness": FeatureSpec(
        "mm", "Peak-to-valley radial deviation from the fit", natural_zero=True
    ),
}

PIPELINE = register(
    Pipeline(
        name="circle_gauge",
        version="1.0",
        summary="Diameter, centre and roundness of one circular feature on a calibrated plane.",
        params_type=CircleGaugeParams,
        run=run,
        features=FEATURES,
        features_of=lambda _params: FEATURES,
        needs=Needs(calibration=frozenset({"intrinsics", "reference_plane"})),
    )
)
