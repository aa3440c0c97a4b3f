"""hole_array: 3-D positions, diameters, pitches and flatness of a hole array measured by a
calibrated stereo pair from one or more stations (paper 000).

Per station (one frame of each of the two cameras): the edge-enhancement feature algorithm
finds each hole's subpixel ellipse in both frames -> holes are matched under the epipolar,
depth and size constraints -> triangulated with the perspective offset of circle centres
corrected -> each view's rims refitted where each hole meets the top surface, the bores'
walls and chamfers below modelled from the plate's thickness (measurement.holes.top_rim),
and triangulated again until they settle -> identified against the nominal layout from the
station's rough prior. Then the stations are stitched by the SVD rigid transform of the
holes they share (ICP optional), the part frame is set from the recipe's datum, and the
features follow with uncertainties, which the job's own redundancy checks (Checks: the
cameras' reprojection residuals and radii, the stitch residuals) and inflates where it
rejects them.

Failure of one station (too few holes, no overlap with the others, a frame missing) does not
fail the job: its ``station_<k>.holes`` feature reports 0 holes with the reason, the holes
the other stations saw are measured as usual, and a hole no kept station saw is reported not
measured (with the reason) and so fails its tolerance. A station where a hole the prior
places in view of both cameras was not found is kept, with the missing holes named.
"""

from collections.abc import Sequence
from dataclasses import replace

from measurement.camera import Calibration
from measurement.errors import InvalidInput, MeasurementError
from measurement.holes.checks import Checks, stitch_check
from measurement.holes.extract import (
    RegionLimits,
)
from measurement.holes.features import job_features
from measurement.holes.overlay import station_overlays
from measurement.holes.recipe import HoleArrayParams, features_of
from measurement.holes.scene import job_scene
from measurement.holes.station import StationReport, measure_station
from measurement.holes.stitch import (
    stitch,
)
from measurement.pipelines.base import (
    Column,
    FeatureSpec,
    InputFile,
    InputImage,
    Needs,
    Pipeline,
    PipelineResult,
    ResultSection,
    register,
)
from measurement.pipelines.inputs import by_group, posed_cameras
from measurement.progress import Progress, StageClock


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: HoleArrayParams,
    progress: Progress,
    files: Sequence[InputFile] = (),
) -> PipelineResult:
    if calibration is None:
        raise InvalidInput("hole_array needs a stereo calibration")
    cameras = posed_cameras(calibration, params.roles)
    layout = params.layout()
    grouped = by_group(images, params.roles)
    limits = params.region_limits or RegionLimits.for_diameters(
        layout.diameters, float(cameras[0][0].camera_matrix[0, 0]), params.distance_mm
    )
    names = [
        f"station{s}.{what}"
        for s in sorted(grouped)
        for what in ("extract", "stereo", "rims", "identify")
    ]
    clock = StageClock(progress, [*names, "stitch", "features", "overlay", "scene"])
    reports = []
    for station in sorted(grouped):
        try:
            reports.append(
                measure_station(station, grouped[station], params, cameras, limits, clock)
            )
        except MeasurementError as exc:
            reports.append(StationReport(station, error=str(exc)))
    checks = Checks.pooled([r.rays for r in reports], [r.radii for r in reports])
    measured = [checks.inflated(r.holes) for r in reports if r.holes is not None]
    with clock.stage("stitch"):
        stitched = stitch(measured, params.icp_distance_mm) if measured else None
        if stitched is not None:
            checks = replace(checks, joins=stitch_check(stitched))
            factor = checks.joins.factor if checks.joins is not None else 1.0
            stitched = replace(stitched, covariances=stitched.covariances * factor**2)
    with clock.stage("features"):
        pose_covariance = calibration.poses[params.roles[1]].covariance
        features, centres = job_features(
            params, layout, reports, stitched, checks, cameras, pose_covariance
        )
    with clock.stage("overlay"):
        drawn = station_overlays(reports, params)
    with clock.stage("scene"):
        scene = job_scene(layout, params, stitched, cameras)
    progress(1.0, "done")
    return PipelineResult(
        features=tuple(features),
        overlays=drawn,
        stage_ms=clock.ms,
        scene=scene,
        vectors=centres,
    )


PIPELINE = register(
    Pipeline(
        name="hole_array",
        version="1.0",
        summary="3-D positions, diameters, pitches and flatness of a hole array from a "
        "calibrated stereo pair over one or more stations, stitched in the part frame "
        "(paper 000).",
        params_type=HoleArrayParams,
        run=run,
        features={
            "hole_<id>.position": FeatureSpec(
                "mm", "true position of a hole (named by the recipe)", natural_zero=True
            ),
            "hole_<id>.diameter": FeatureSpec("mm", "diameter of a hole"),
            "pitch_<a>_<b>": FeatureSpec("mm", "distance between two holes"),
            "flatness": FeatureSpec("mm", "flatness of the hole centres", natural_zero=True),
            "station_<k>.holes": FeatureSpec("count", "holes a station contributed"),
        },
        features_of=features_of,
        needs=Needs(
            cameras=2,
            calibration=frozenset({"intrinsics", "camera_poses"}),
            grouping="stations",
            images=(2, 128),
        ),
        sections=(
            ResultSection(
                "stations",
                "Stations",
                "table",
                r"^station_(\d+)\.holes$",
                "Station",
                (
                    Column("Holes", ("measured",), "number", 0),
                    Column("Status", ("status",), "status"),
                    Column("Stitch RMS mm", ("stitch_rms_mm", "stitch"), "number"),
                    Column("Shared holes", ("shared_holes",)),
                    Column("Reprojection RMS px", ("reprojection_rms_px",), "number", 3),
                    Column("Problem", ("error",), "problem"),
                ),
            ),
            ResultSection(
                "holes",
                "Holes (part frame, mm)",
                "grouped",
                r"^hole_(.+)\.(position|x|y|z|diameter)$",
                "Hole",
                tuple(
                    Column(label, (key,), "number")
                    for label, key in (
                        ("True position", "position"),
                        ("X", "x"),
                        ("Y", "y"),
                        ("Z", "z"),
                        ("Diameter", "diameter"),
                    )
                ),
            ),
            ResultSection("centres", "Hole centres (part frame)", "vectors", r"^hole_.*\.centre$"),
        ),
    )
)
