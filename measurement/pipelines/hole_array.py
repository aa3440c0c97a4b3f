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

import re
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Annotated, Literal

import cv2
import numpy as np
from annotated_types import Ge, Gt, Interval, Len

from measurement.camera import Calibration, project_points
from measurement.consistency import Consistency
from measurement.errors import InvalidInput, MeasurementError, PatternNotFound
from measurement.holes.extract import (
    EdgeEnhancement,
    Extraction,
    RegionLimits,
    extract_holes,
    grey_frames,
    stage_montage,
)
from measurement.holes.report import array_features, neighbour_pairs
from measurement.holes.scene import StationCamera, hole_scene
from measurement.holes.sensitivity import StationImages, frame_pixels, stitched_centre_covariance
from measurement.holes.stereo import (
    Matches,
    StereoHoles,
    StereoPair,
    holes_plane_normal,
    match_holes,
    triangulate_holes,
)
from measurement.holes.stitch import (
    Datum,
    Layout,
    StationFit,
    StationHoles,
    Stitched,
    best_fit_datum,
    hole_datum,
    identify,
    prior_pose,
    stitch,
)
from measurement.holes.top_rim import HoleIn3D, HoleSection, refine_top_rims
from measurement.images import to_display_bgr
from measurement.pipelines.base import (
    Column,
    FeatureSpec,
    InputImage,
    MeasuredFeature,
    MeasuredVector,
    Needs,
    Overlay,
    Pipeline,
    PipelineResult,
    ResultSection,
    register,
)
from measurement.pipelines.inputs import PosedCamera, by_group, posed_cameras
from measurement.pose import camera_centre
from measurement.progress import Progress, StageClock
from measurement.scene import Scene3D

HOLE_ID = re.compile(r"^[A-Za-z0-9]{1,16}$")
OVERLAY_WIDTH_PX = 1600


@dataclass(frozen=True)
class NominalHole:
    """A hole of the part in its CAD frame: centre (x, y, z) mm, diameter mm."""

    id: Annotated[str, Len(1, 16)]
    x: float
    y: float
    diameter: Annotated[float, Gt(0)]
    z: float = 0.0

    def __post_init__(self) -> None:
        if not HOLE_ID.match(self.id):
            raise InvalidInput(f"hole id '{self.id}': use 1-16 letters or digits")


@dataclass(frozen=True)
class StationPrior:
    """Where the part roughly lies at a station, as the reference camera sees it: the part
    origin ``origin_mm`` (X to image right, Y to image up, mm on the part's plane) from the
    point below the image centre, and the part's X axis turned ``turn_deg`` from image right
    towards image up. A third of the smallest hole spacing off is still identified."""

    station: Annotated[int, Ge(0)]
    origin_mm: tuple[float, float]
    turn_deg: float = 0.0


@dataclass(frozen=True)
class HoleArrayParams:
    """Recipe parameters.

    holes: the nominal layout (ids name the features: hole_<id>.position, .x, .y, .z,
    .diameter; pitch_<a>_<b>; flatness). stations: a prior per station index (frames with
    no station belong to station 0). datum: "best_fit" (least-squares fit of the measured
    holes onto the layout) or "holes" (3-2-1: the plane of the centres, datum_holes =
    (origin hole, direction hole)). pitches: the hole pairs to report, None for the
    layout's neighbours. roles: the two cameras (the first is the rig's reference).
    distance_mm: the range of distances of the holes from the reference camera (matching
    and default region limits). max_epipolar_px: matching tolerance on the epipolar line.
    region_limits: stage 4's limits, None to derive them from the diameters and distances.
    icp_distance_mm: refine each station's stitching by ICP within this pairing distance;
    None: no ICP. stage_images: return each station's stage windows as overlays.
    thickness_mm, chamfer_mm: the plate's thickness and the 45 degree chamfer at each hole's
    top rim (that wide and deep): inside each hole the cameras see the chamfer and, on the
    far side, the bore's wall; with these the edges are fitted at the top rim, where the hole
    meets the top surface (measurement.holes.top_rim). Both 0: a thin sheet.
    """

    holes: Annotated[tuple[NominalHole, ...], Len(1, 500)]
    stations: Annotated[tuple[StationPrior, ...], Len(1, 64)]
    datum: Literal["best_fit", "holes"] = "best_fit"
    datum_holes: tuple[str, str] | None = None
    pitches: tuple[tuple[str, str], ...] | None = None
    roles: tuple[str, str] = ("left", "right")
    distance_mm: tuple[Annotated[float, Gt(0)], Annotated[float, Gt(0)]] = (100.0, 1000.0)
    max_epipolar_px: Annotated[float, Interval(gt=0, le=50)] = 2.0
    edge: EdgeEnhancement = field(default_factory=EdgeEnhancement)
    region_limits: RegionLimits | None = None
    icp_distance_mm: Annotated[float, Gt(0)] | None = None
    stage_images: bool = True
    thickness_mm: Annotated[float, Interval(ge=0, le=100)] = 0.0
    chamfer_mm: Annotated[float, Interval(ge=0, le=10)] = 0.0

    def __post_init__(self) -> None:
        ids = [h.id for h in self.holes]
        if len(set(ids)) != len(ids):
            raise InvalidInput("hole ids must be unique")
        if len({s.station for s in self.stations}) != len(self.stations):
            raise InvalidInput("each station needs exactly one prior")
        if self.datum == "holes":
            if self.datum_holes is None or not set(self.datum_holes) <= set(ids):
                raise InvalidInput("datum 'holes' needs datum_holes: two ids of the layout")
            if self.datum_holes[0] == self.datum_holes[1]:
                raise InvalidInput("the two datum holes must differ")
        for a, b in self.pitches or ():
            if a not in ids or b not in ids or a == b:
                raise InvalidInput(f"pitch ({a}, {b}) must name two different holes")
        if not self.distance_mm[0] < self.distance_mm[1]:
            raise InvalidInput("distance_mm: the nearest must be below the farthest")
        if self.roles[0] == self.roles[1]:
            raise InvalidInput("roles must name two different cameras")
        if self.chamfer_mm >= min(h.diameter for h in self.holes) / 2:
            raise InvalidInput("chamfer_mm must be below the smallest hole's radius")
        if self.chamfer_mm > self.thickness_mm:
            raise InvalidInput("chamfer_mm cannot exceed thickness_mm (a chamfer is cut into it)")

    @property
    def section(self) -> HoleSection:
        return HoleSection(self.thickness_mm, self.chamfer_mm)

    def layout(self) -> Layout:
        return Layout(
            tuple(h.id for h in self.holes),
            np.array([[h.x, h.y, h.z] for h in self.holes], dtype=np.float64),
            np.array([h.diameter for h in self.holes], dtype=np.float64),
        )

    def pitch_pairs(self) -> tuple[tuple[str, str], ...]:
        return self.pitches if self.pitches is not None else neighbour_pairs(self.layout())


def features_of(params: HoleArrayParams) -> Mapping[str, FeatureSpec]:
    out = {}
    for h in params.holes:
        out[f"hole_{h.id}.position"] = FeatureSpec(
            "mm", f"true position of hole {h.id} (2 x radial XY deviation from nominal)"
        )
        for axis in "xyz":
            out[f"hole_{h.id}.{axis}"] = FeatureSpec("mm", f"hole {h.id} centre {axis}, part frame")
        out[f"hole_{h.id}.diameter"] = FeatureSpec("mm", f"diameter of hole {h.id}")
    for a, b in params.pitch_pairs():
        out[f"pitch_{a}_{b}"] = FeatureSpec("mm", f"distance between holes {a} and {b}")
    out["flatness"] = FeatureSpec("mm", "peak-to-valley of the hole centres about their plane")
    for s in params.stations:
        out[f"station_{s.station}.holes"] = FeatureSpec(
            "count", f"holes station {s.station} contributed (0: the station failed)"
        )
    return out


@dataclass(eq=False)
class StationReport:
    """What became of one station: its measured holes (None if it failed), the reason it
    failed or the holes it missed, and what to draw."""

    station: int
    holes: StationHoles | None = None
    error: str | None = None
    missing: tuple[str, ...] = ()
    extractions: tuple[Extraction, ...] = ()
    stereo: StereoHoles | None = None
    images: StationImages | None = None  # what the calibration's uncertainty is propagated on
    image: np.ndarray | None = None
    labels: dict[int, str] = field(default_factory=dict)  # first view's hole -> layout id
    rays: Consistency | None = None  # the two views' rays against the centres' u
    radii: Consistency | None = None  # the two views' radii against the diameters' u


def measure_station(
    station: int,
    images: Mapping[str, InputImage],
    params: HoleArrayParams,
    cameras: tuple[PosedCamera, ...],
    limits: RegionLimits,
    clock: StageClock,
) -> StationReport:
    """One station's holes in its ref frame, identified; MeasurementError for a station that
    gives none."""
    report = StationReport(station)
    layout = params.layout()
    prior = next((p for p in params.stations if p.station == station), None)
    if prior is None:
        raise InvalidInput(f"no prior for station {station}: add it to the recipe's stations")
    missing_roles = [r for r in params.roles if r not in images]
    if missing_roles:
        raise InvalidInput(f"station {station} has no frame of camera {', '.join(missing_roles)}")
    # the two frames in parallel: OpenCV and most numpy kernels release the GIL
    with clock.stage(f"station{station}.extract"), ThreadPoolExecutor(max_workers=2) as pool:
        frames = {role: images[role].pixels() for role in params.roles}  # decoded here
        found = tuple(
            pool.map(
                lambda k: extract_holes(
                    frames[params.roles[k]],
                    cameras[k][0],
                    limits,
                    params.edge,
                    params.stage_images,
                ),
                range(2),
            )
        )
    report.image = frames[params.roles[0]]
    with clock.stage(f"station{station}.stereo"):
        pair = StereoPair.of(*cameras)
        matches = match_holes(
            pair,
            found[0].holes,
            found[1].holes,
            layout.diameters,
            params.distance_mm,
            params.max_epipolar_px,
        )
        if len(matches.pairs) == 0:
            counts = " and ".join(
                f"{len(f.holes)} in {r}" for f, r in zip(found, params.roles, strict=True)
            )
            raise PatternNotFound(
                f"no hole matched between the cameras ({counts}): is the part in view of both, "
                "and distance_mm right?"
            )
        stereo = triangulate_holes(pair, found[0].holes, found[1].holes, matches)
    with clock.stage(f"station{station}.rims"):
        found, matches, stereo = _top_rims(frames, found, matches, stereo, pair, cameras, params)
    report.extractions = found
    report.stereo = stereo
    with clock.stage(f"station{station}.identify"):
        R_prior, t_prior = prior_pose(
            stereo.centres,
            holes_plane_normal(pair, stereo.centres),
            prior.origin_mm,
            prior.turn_deg,
        )
        index, pose = identify(stereo.centres, layout, R_prior, t_prior)
        known = index >= 0
        if not known.any():
            raise PatternNotFound(
                f"none of the {len(index)} holes measured matches the layout near the prior: "
                "check the station's origin_mm and turn_deg"
            )
        report.labels = {
            int(stereo.pairs[n, 0]): layout.ids[i] for n, i in enumerate(index) if i >= 0
        }
        # the station's redundancy, to check the stated u (measurement.consistency)
        radius_chi2 = stereo.radius_chi2[known]
        report.rays = Consistency(
            RAYS, float(np.sum(stereo.reprojection_chi2[known])), int(known.sum())
        )
        report.radii = Consistency(
            RADII, float(np.nansum(radius_chi2)), int(np.isfinite(radius_chi2).sum())
        )
        report.holes = StationHoles(
            station,
            tuple(layout.ids[i] for i in index[known]),
            stereo.centres[known],
            stereo.covariances[known],
            stereo.diameters[known],
            stereo.diameter_std[known],
        )
        report.missing = _missing(report, layout, cameras, pose.apply(layout.positions), limits)
        rows = np.flatnonzero(known)
        report.images = StationImages(
            report.holes,
            np.stack(
                [
                    frame_pixels(
                        np.array([found[k].holes[i].ellipse.centre for i in stereo.pairs[rows, k]])
                        - stereo.correction_px[rows, k],
                        cameras[k][0],
                    )
                    for k in range(2)
                ]
            ),
        )
    return report


# each round predicts the walls from the round before; the first starts from the openings'
# holes, which the walls bias by up to a few pixels, and rounds stop once the holes move less
# than a tenth of a pixel
RIM_ROUNDS = 3
RIM_SETTLED_PX = 0.1


def _top_rims(
    frames: Mapping[str, np.ndarray],
    found: tuple[Extraction, ...],
    matches: Matches,
    stereo: StereoHoles,
    pair: StereoPair,
    cameras: tuple[PosedCamera, ...],
    params: HoleArrayParams,
) -> tuple[tuple[Extraction, ...], Matches, StereoHoles]:
    """The matched holes refitted at their top rims (measurement.holes.top_rim) from the
    3-D estimate of the round before; a hole whose top rim a view does not show leaves the
    matches, with the reason."""
    greys = [grey_frames(frames[role])[0] for role in params.roles]
    focal = pair.first[0].camera_matrix[0, 0]
    for round_ in range(RIM_ROUNDS):
        before = stereo.centres
        # a hole without a rim in either view (no diameter) starts from its ellipses' size
        radius = np.where(
            np.isfinite(stereo.diameters),
            stereo.diameters / 2,
            [
                _ellipse_radius_mm(pair, found, ij, c)
                for ij, c in zip(matches.pairs, stereo.centres, strict=True)
            ],
        )
        holes = [
            HoleIn3D(c, float(r), stereo.normal)
            for c, r in zip(stereo.centres, radius, strict=True)
        ]
        views = [list(f.holes) for f in found]
        dropped = [list(f.dropped) for f in found]
        failed: dict[int, str] = {}
        for k in range(2):
            images = [found[k].holes[i] for i in matches.pairs[:, k]]
            half = max(
                3,
                min(
                    params.edge.profile_half_length_px, int(0.4 * min(i.ellipse.b for i in images))
                ),
            )
            refined = refine_top_rims(
                greys[k],
                pair.cameras[k],
                cameras[k][0],
                holes,
                params.section,
                images,
                half,
                params.edge.max_rim_points,
                search=round_ == 0,
            )
            for n, (i, r) in enumerate(zip(matches.pairs[:, k], refined, strict=True)):
                if isinstance(r, str):
                    failed.setdefault(n, f"{params.roles[k]}: {r}")
                else:
                    views[k][i] = r
        for n, why in failed.items():
            x, y = found[0].holes[matches.pairs[n, 0]].ellipse.centre
            dropped[0].append(f"hole at ({x:.0f}, {y:.0f}) px: top rim not found ({why})")
        keep = [n for n in range(len(matches.pairs)) if n not in failed]
        found = tuple(Extraction(tuple(v), tuple(d)) for v, d in zip(views, dropped, strict=True))
        pairs = matches.pairs[keep]
        if len(pairs) == 0:
            raise PatternNotFound("no hole showed its top rim in both cameras")
        unmatched = tuple(np.setdiff1d(np.arange(len(found[k].holes)), pairs[:, k]) for k in (0, 1))
        matches = Matches(pairs, matches.epipolar_px[keep], (unmatched[0], unmatched[1]))
        stereo = triangulate_holes(pair, found[0].holes, found[1].holes, matches)
        moved = np.linalg.norm(stereo.centres - before[keep], axis=1) * focal / stereo.centres[:, 2]
        if moved.max() < RIM_SETTLED_PX:
            break
    return found, matches, stereo


def _ellipse_radius_mm(
    pair: StereoPair, found: tuple[Extraction, ...], ij: np.ndarray, centre: np.ndarray
) -> float:
    """A hole's radius (mm) from its first view's ellipse at the centre's distance."""
    ellipse = found[0].holes[ij[0]].ellipse
    cam, R, t = pair.first
    depth = float((R @ centre + t)[2])
    return float(np.sqrt(ellipse.a * ellipse.b) * depth / cam.camera_matrix[0, 0])


def _missing(
    report: StationReport,
    layout: Layout,
    cameras: tuple[PosedCamera, ...],
    predicted: np.ndarray,
    limits: RegionLimits,
) -> tuple[str, ...]:
    """Layout holes that the station's pose puts wholly inside both frames but that were not
    measured (occluded, damaged or dirty)."""
    assert report.holes is not None
    inside = np.ones(len(layout.ids), dtype=bool)
    for cam, R, t in cameras:
        px = project_points(predicted @ R.T + t, cam)
        margin = limits.major_axis_px[1] / 2
        inside &= (
            (px[:, 0] > margin)
            & (px[:, 0] < cam.width - margin)
            & (px[:, 1] > margin)
            & (px[:, 1] < cam.height - margin)
        )
    return tuple(
        h for h, ok in zip(layout.ids, inside, strict=True) if ok and h not in report.holes.ids
    )


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: HoleArrayParams,
    progress: Progress,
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
    checks = Checks.pooled(reports)
    measured = [checks.inflated(r.holes) for r in reports if r.holes is not None]
    with clock.stage("stitch"):
        stitched = stitch(measured, params.icp_distance_mm) if measured else None
        if stitched is not None:
            checks = replace(checks, joins=_stitch_check(stitched))
            factor = checks.joins.factor if checks.joins is not None else 1.0
            stitched = replace(stitched, covariances=stitched.covariances * factor**2)
    with clock.stage("features"):
        pose_covariance = calibration.poses[params.roles[1]].covariance
        features, centres = _features(
            params, layout, reports, stitched, checks, cameras, pose_covariance
        )
    with clock.stage("overlay"):
        overlays = _overlays(reports, params)
    with clock.stage("scene"):
        scene = _scene(layout, params, stitched, cameras)
    progress(1.0, "done")
    return PipelineResult(
        features=tuple(features),
        overlays=overlays,
        stage_ms=clock.ms,
        scene=scene,
        vectors=centres,
    )


RAYS = "the two cameras' rays to the holes (their reprojection residuals)"
RADII = "the two cameras' hole radii (their differences)"
JOINS = "the stitch residuals (the holes stations share)"


@dataclass(frozen=True)
class Checks:
    """The job's own redundancy against its stated u, pooled over the stations (one
    method, one rig): rays and radii from each station's two views, joins from the stitch;
    each multiplies the u it checks where it rejects it (measurement.consistency)."""

    rays: Consistency
    radii: Consistency
    joins: Consistency | None = None

    @classmethod
    def pooled(cls, reports: Sequence[StationReport]) -> "Checks":
        def pool(what: str, checks: Sequence[Consistency | None]) -> Consistency:
            found = [c for c in checks if c is not None]
            return Consistency(what, sum(c.chi2 for c in found), sum(c.dof for c in found))

        return cls(pool(RAYS, [r.rays for r in reports]), pool(RADII, [r.radii for r in reports]))

    @property
    def rims(self) -> Consistency:
        """The check of the rims behind the centres: where the views' radii disagree beyond
        their u, their rims are not what the fit modelled (a wall taken for the rim, say),
        and the centres fitted to the same rims are no surer; else the rays' check."""
        return max(self.rays, self.radii, key=lambda c: c.factor)

    def inflated(self, holes: StationHoles) -> StationHoles:
        """A station's holes with the u the checks support."""
        return replace(
            holes,
            covariances=holes.covariances * self.rims.factor**2,
            diameter_std=holes.diameter_std * self.radii.factor,
        )

    def of(self, feature: str) -> dict[str, float | str]:
        """The u_inflation of a feature (the factor the measurement's part of its u was
        multiplied by; the calibration's share is added as it is) and the warning that says
        why; empty where no check inflated it. The residuals the checks read carry the
        calibration's own error too, so where it dominates they inflate on the safe side."""
        found = [self.radii] if feature.endswith(".diameter") else [self.rims, self.joins]
        checks = [c for c in found if c is not None]
        warnings = [w for c in checks if (w := c.warning())]
        if not warnings:
            return {}
        factor = float(np.prod([c.factor for c in checks]))
        return {"u_inflation": factor, "warning": "; ".join(warnings)}


def _stitch_check(stitched: Stitched) -> Consistency | None:
    """The stations' joins against the covariances of the holes they share; None where no
    station was joined to another."""
    joined = [f for f in stitched.stations if f.transform is not None and not f.base]
    if not joined:
        return None
    return Consistency(JOINS, sum(f.chi2 for f in joined), sum(f.dof for f in joined))


def _station_feature(
    r: StationReport, fit: StationFit | None, error: str | None
) -> MeasuredFeature:
    """What a station gave: its hole count (0: it failed, with the error), its status and
    how it was stitched, its residuals and their checks."""
    details: dict[str, float | str] = {"status": "failed" if error else "ok"}
    if error:
        details["error"] = error
    elif fit is not None and fit.base:
        details["stitch"] = "base"  # the stitched frame is this station's
    elif fit is not None:
        details["stitch_rms_mm"] = fit.residual_rms_mm
        details["shared_holes"] = " ".join(sorted(fit.shared))
        if fit.dof > 0:
            details["stitch_birge_ratio"] = Consistency(JOINS, fit.chi2, fit.dof).birge_ratio
    if r.missing and not error:
        details["status"] = "incomplete"
        details["error"] = (
            f"hole(s) {', '.join(r.missing)} lie in view of both cameras but were not "
            "found: occluded, damaged or dirty?"
        )
    if r.stereo is not None:
        details["reprojection_rms_px"] = float(np.sqrt(np.mean(r.stereo.residual_px**2)))
    for key, check in (("reprojection", r.rays), ("radius", r.radii)):
        if check is not None and check.dof > 0:
            details[f"{key}_birge_ratio"] = check.birge_ratio
    count = 0 if error or r.holes is None else len(r.holes.ids)
    return MeasuredFeature(f"station_{r.station}.holes", float(count), "count", None, details)


def _features(
    params: HoleArrayParams,
    layout: Layout,
    reports: Sequence[StationReport],
    stitched: Stitched | None,
    checks: Checks,
    cameras: tuple[PosedCamera, ...],
    pose_covariance: np.ndarray | None,
) -> tuple[list[MeasuredFeature], tuple[MeasuredVector, ...]]:
    """The recipe's features, and each measured hole's centre in the part frame with its
    3 x 3 covariance."""
    failed = {r.station: r.error for r in reports if r.error}
    fits = {f.station: f for f in stitched.stations} if stitched is not None else {}
    for s, f in fits.items():
        if f.error:
            failed[s] = f"not stitched: {f.error}"
    out = [_station_feature(r, fits.get(r.station), failed.get(r.station)) for r in reports]
    if stitched is None or not stitched.ids:
        reason = "no station measured any hole: " + "; ".join(
            f"station {s}: {e}" for s, e in failed.items()
        )
        return out + [
            MeasuredFeature.missing(n, spec.unit, reason)
            for n, spec in features_of(params).items()
            if not n.startswith("station_")
        ], ()
    usable = _usable(stitched)
    ids = tuple(stitched.ids[k] for k in usable)
    datum = _datum(params, layout, ids)
    reason_by_hole = _why_unmeasured(layout, reports, failed, ids)
    shared = None
    if pose_covariance is not None:
        shared = stitched_centre_covariance(
            [r.images for r in reports if r.images is not None],
            cameras,
            pose_covariance,
            ids,
            params.icp_distance_mm,
        )
    try:
        computed = array_features(
            ids,
            stitched.centres[usable],
            stitched.covariances[usable],
            layout,
            datum,
            params.pitch_pairs(),
            shared,
        )
    except MeasurementError as exc:
        return out + [
            MeasuredFeature.missing(n, spec.unit, f"the part frame could not be set: {exc}")
            for n, spec in features_of(params).items()
            if not n.startswith("station_")
        ], ()
    values = {
        n: (v, u, uc)
        for n, v, u, uc in zip(
            computed.names,
            computed.values,
            computed.uncertainties,
            computed.u_calibration,
            strict=True,
        )
    }
    for k, h in zip(usable, ids, strict=True):
        values[f"hole_{h}.diameter"] = (stitched.diameters[k], stitched.diameter_std[k], None)
    seen = {stitched.ids[k]: stitched.seen_in[k] for k in usable}
    for name, spec in features_of(params).items():
        if name.startswith("station_"):
            continue
        if name not in values or not np.isfinite(values[name][0]):
            holes = re.findall(r"hole_(\w+)\.|pitch_(\w+)_(\w+)", name)
            reason = "; ".join(
                reason_by_hole.get(h, "") for group in holes for h in group if h in reason_by_hole
            ) or ("fewer than 4 holes measured" if name == "flatness" else "not measured")
            out.append(MeasuredFeature.missing(name, spec.unit, reason))
            continue
        value, u, u_cal = values[name]
        details: dict[str, float | str] = {"datum": params.datum}
        if u_cal is not None:
            details["u_calibration"] = (
                float(u_cal)
                if shared is not None
                else "not known: the calibration has no pose covariance"
            )
        hole = name.split(".")[0][5:] if name.startswith("hole_") else None
        if hole is not None:
            details["stations"] = " ".join(str(s) for s in seen[hole])
        details.update(checks.of(name))
        natural = name.endswith(".position") or name == "flatness"
        out.append(MeasuredFeature(name, float(value), spec.unit, float(u), details, natural))
    centres = tuple(
        MeasuredVector(
            f"hole_{h}.centre", ("x", "y", "z"), ("mm",) * 3, *computed.centre(h), "part"
        )
        for h in sorted(ids)
    )
    return out, centres


def _usable(stitched: Stitched) -> list[int]:
    """Indices of the stitched holes seen by a station that was stitched (holes only
    stations left out saw are out)."""
    keep = {s.station for s in stitched.stations if s.transform is not None}
    return [k for k, seen in enumerate(stitched.seen_in) if keep.intersection(seen)]


def _datum(params: HoleArrayParams, layout: Layout, ids: Sequence[str]) -> Datum:
    if params.datum == "best_fit":
        return best_fit_datum(layout, ids)
    assert params.datum_holes is not None  # the params' validator requires them
    return hole_datum(layout, ids, *params.datum_holes)


def _scene(
    layout: Layout,
    params: HoleArrayParams,
    stitched: Stitched | None,
    cameras: tuple[PosedCamera, ...],
) -> Scene3D | None:
    """The 3D view in the part frame: the stitched holes against nominal, their plane, and
    each stitched station's cameras; None where no part frame could be set."""
    if stitched is None:
        return None
    usable = _usable(stitched)
    ids = tuple(stitched.ids[k] for k in usable)
    centres = stitched.centres[usable]
    try:
        to_part = _datum(params, layout, ids)(centres)
    except MeasurementError:
        return None
    posed = []
    for fit in stitched.stations:
        if fit.transform is None:
            continue
        for role, (cam, R_cam_ref, t_cam_ref) in zip(params.roles, cameras, strict=True):
            R = to_part.R_target_source @ fit.transform.R_target_source @ R_cam_ref.T
            centre = to_part.apply(fit.transform.apply(camera_centre(R_cam_ref, t_cam_ref)[None]))[
                0
            ]
            posed.append(StationCamera(f"station {fit.station} {role}", R, centre, cam))
    return hole_scene(
        ids,
        to_part.apply(centres),
        stitched.diameters[usable],
        layout.positions[layout.index(ids)],
        posed,
    )


def _why_unmeasured(
    layout: Layout,
    reports: Sequence[StationReport],
    failed: Mapping[int, str | None],
    ids: Sequence[str],
) -> dict[str, str]:
    """Why each layout hole missing from ``ids`` was not measured: the stations that had it
    in view but did not find it, else the failed stations."""
    out = {}
    for h in layout.ids:
        if h in ids:
            continue
        missed = [r.station for r in reports if h in r.missing and r.station not in failed]
        if missed:
            where = ", ".join(str(s) for s in missed)
            out[h] = (
                f"hole {h} was in view of both cameras at station {where} but not found there: "
                "occluded, damaged or dirty?"
            )
            continue
        why = f"hole {h} was seen by no station that was measured and stitched"
        if failed:
            why += " (" + "; ".join(f"station {s}: {e}" for s, e in failed.items()) + ")"
        out[h] = why
    return out


def _overlays(reports: Sequence[StationReport], params: HoleArrayParams) -> tuple[Overlay, ...]:
    out = []
    for r in reports:
        if r.image is None:
            continue
        out.append(_station_overlay(r, params))
        if params.stage_images:
            for role, found in zip(params.roles, r.extractions, strict=True):
                if found.holes:
                    out.append(
                        Overlay(f"station{r.station}_{role}_stages.png", stage_montage(found.holes))
                    )
    return tuple(out)


def _station_overlay(report: StationReport, params: HoleArrayParams) -> Overlay:
    """The reference camera's frame, reduced: rim points (green), hole ids (yellow), the
    station's status."""
    image = report.image
    assert image is not None
    step = max(1, -(-image.shape[1] // OVERLAY_WIDTH_PX))
    scale = 1.0 / step
    small = np.ascontiguousarray(image[::step, ::step])  # a preview: no need to average
    canvas = to_display_bgr(small if small.ndim == 2 else cv2.cvtColor(small, cv2.COLOR_BGR2GRAY))
    first = report.extractions[0] if report.extractions else None
    for k, hole in enumerate(first.holes if first else ()):
        pts = np.round(hole.rim_px * scale).astype(int)
        pts = pts[
            (pts[:, 0] >= 0)
            & (pts[:, 0] < canvas.shape[1])
            & (pts[:, 1] >= 0)
            & (pts[:, 1] < canvas.shape[0])
        ]
        canvas[pts[:, 1], pts[:, 0]] = (0, 200, 0)
        x, y = hole.rim_px.mean(axis=0) * scale
        cv2.putText(
            canvas,
            report.labels.get(k, "?"),
            (int(x) + 12, int(y) - 12),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (0, 220, 255),
            2,
            cv2.LINE_AA,
        )
    status = report.error or (f"missing {', '.join(report.missing)}" if report.missing else "ok")
    cv2.putText(
        canvas,
        f"station {report.station}: {status}"[:120],
        (10, 28),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.7,
        (0, 220, 255),
        2,
        cv2.LINE_AA,
    )
    return Overlay(f"station{report.station}_holes.png", canvas)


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
                "mm", "true position of a hole (named by the recipe)"
            ),
            "hole_<id>.diameter": FeatureSpec("mm", "diameter of a hole"),
            "pitch_<a>_<b>": FeatureSpec("mm", "distance between two holes"),
            "flatness": FeatureSpec("mm", "flatness of the hole centres"),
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
            ResultSection("centres", "Hole centres (part frame)", "vectors", r"^hole_.*\.centre$"),
        ),
    )
)
