"""One station of a hole_array job: its two frames' holes extracted, matched, triangulated,
refitted at their top rims and identified against the layout."""

from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from measurement.camera import project_points
from measurement.consistency import Consistency
from measurement.errors import InvalidInput, PatternNotFound
from measurement.holes.checks import RADII, RAYS
from measurement.holes.extract import (
    Extraction,
    RegionLimits,
    extract_holes,
    grey_frames,
)
from measurement.holes.recipe import HoleArrayParams
from measurement.holes.sensitivity import StationImages, frame_pixels
from measurement.holes.stereo import (
    Matches,
    StereoHoles,
    StereoPair,
    holes_plane_normal,
    match_holes,
    triangulate_holes,
)
from measurement.holes.stitch import (
    Layout,
    StationHoles,
    identify,
    prior_pose,
)
from measurement.holes.top_rim import HoleIn3D, refine_top_rims
from measurement.pipelines.base import (
    InputImage,
)
from measurement.pipelines.inputs import PosedCamera
from measurement.progress import StageClock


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
