"""planar_gauge: lengths, diameters, angles and form of backlit parts on a calibrated plane
(paper 001).

Stages (measurement.planar): stack the frames, find each region's subpixel edge and fit it
(edges), compute the dimensions (dimensions), check the fits' uncertainty against the
stack's two halves (repeat), propagate the calibration's covariance and the part height's
uncertainty (measurement.uncertainty), warn where a side wall may be seen (side_walls), and
report (report, overlay, scene).
"""

from collections.abc import Mapping, Sequence

import numpy as np

from measurement.camera import Calibration, CameraIntrinsics, PlanePose, image_to_plane
from measurement.errors import InvalidInput
from measurement.gauging import FORM_KINDS, ROUND_KINDS
from measurement.pipelines.base import (
    FeatureSpec,
    InputFile,
    InputImage,
    Needs,
    Pipeline,
    PipelineResult,
    register,
)
from measurement.planar import report
from measurement.planar.dimensions import dimensions, fit_uncertainties
from measurement.planar.edges import (
    RegionEdge,
    edge_contours,
    fit_region_edge,
    locate_edges,
    stack_frames,
)
from measurement.planar.overlay import draw_overlay
from measurement.planar.recipe import PlanarGaugeParams, features_of
from measurement.planar.repeat import split_half_check
from measurement.planar.scene import build_scene
from measurement.planar.side_walls import bores, side_wall_warnings
from measurement.progress import Progress, StageClock
from measurement.uncertainty import Evaluate, calibration_uncertainty


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: PlanarGaugeParams,
    progress: Progress,
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    if calibration is None:
        raise InvalidInput("planar_gauge needs a calibration with a reference plane")
    roles = {i.role for i in images}
    if len(roles) != 1:
        raise InvalidInput(f"planar_gauge takes frames of one camera, got roles {sorted(roles)}")
    role = images[0].role
    camera, plane = calibration.camera(role), calibration.reference_plane(role)
    measuring = plane.raised(params.part_height_mm)
    clock = StageClock(progress, ["stack", "edges", "fit", "repeat", "uncertainty", "overlay"])
    with clock.stage("stack"):
        stacked = stack_frames(images, camera)
    with clock.stage("edges"):
        contours = edge_contours(stacked, params)
        found = locate_edges(stacked, params, camera, plane, contours)
    with clock.stage("fit"):
        edges = {name: f.edge for name, f in found.items()}
        values = dimensions(params, edges)
        u_fit = fit_uncertainties(params, edges)
    with clock.stage("repeat"):
        repeat = split_half_check(images, params, camera, plane, contours)
        if repeat is not None:  # its factor scales the random part, not the Type B
            u_random = fit_uncertainties(params, {name: f.random for name, f in found.items()})
            u_b2 = np.maximum(u_fit**2 - u_random**2, 0.0)
            u_fit = np.sqrt((repeat.factor * u_random) ** 2 + u_b2)
    with clock.stage("uncertainty"):
        u_cal, with_cov = calibration_uncertainty(
            _refitted(params, found),
            camera,
            plane,
            params.part_height_mm,
            params.part_height_uncertainty_mm,
        )
    warnings = side_wall_warnings(
        params, edges, plane, bores(stacked, params, edges, camera, measuring)
    )
    features = report.features(
        params,
        found,
        values,
        u_fit,
        u_cal,
        frames=len(images),
        with_covariance=with_cov,
        repeat=repeat,
        warnings=warnings,
    )
    with clock.stage("overlay"):
        overlay = draw_overlay(stacked, params, found, features, camera, measuring)
    progress(1.0, "done")
    return PipelineResult(
        features=features,
        overlays=(overlay,),
        stage_ms=clock.ms,
        scene=build_scene(params, found, camera, plane, role),
    )


def _refitted(params: PlanarGaugeParams, found: Mapping[str, RegionEdge]) -> Evaluate:
    """The dimensions as a function of the calibration: each region's inlier edge points
    back-projected through (camera, measuring plane) and fitted again."""

    def evaluate(cam: CameraIntrinsics, measuring: PlanePose) -> np.ndarray:
        refit = {}
        for region in params.regions:
            f = found[region.name]
            refit[region.name], _ = fit_region_edge(
                image_to_plane(f.points_px[f.inliers], cam, measuring), region
            )
        return dimensions(params, refit)

    return evaluate


PIPELINE = register(
    Pipeline(
        name="planar_gauge",
        version="1.0",
        summary="Distances, diameters, angles and form of backlit parts on a calibrated plane "
        "(paper 001), from one or more stacked frames of one camera.",
        params_type=PlanarGaugeParams,
        run=run,
        features={
            kind: FeatureSpec(
                "deg" if kind == "angle" else "mm",
                f"{kind} (named by the recipe)",
                natural_zero=kind in FORM_KINDS,
            )
            for kind in ("distance", "angle", "straightness", *ROUND_KINDS)
        },
        features_of=features_of,
        needs=Needs(calibration=frozenset({"intrinsics", "reference_plane"}), images=(1, 64)),
    )
)
