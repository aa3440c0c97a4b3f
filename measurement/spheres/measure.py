"""One image set of the artefact (an image per camera): outlines -> cones -> matched and
triangulated centres -> identified spheres -> the artefact's pose and the TCP.

What each step refuses: a view that sees too little of an outline does not measure that
sphere there (the image border, another sphere in front); a sphere whose measured diameter
is not its artefact sphere's is left out; fewer than three identified spheres, collinear
ones, or an identification that is ambiguous or mirrored refuse the set (identify raises).
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from measurement.consistency import Consistency
from measurement.errors import DegenerateFit, MeasurementError
from measurement.geometry import PosedCamera
from measurement.images import to_grey
from measurement.progress import StageClock
from measurement.spheres.artefact import SphereArtefact
from measurement.spheres.calibration_share import centres_share
from measurement.spheres.centres import MeasuredSphere, match, measure_sphere
from measurement.spheres.cone import Cone, fit_cone
from measurement.spheres.identify import Identification, identify
from measurement.spheres.outline import Outline, outlines
from measurement.spheres.pose import ArtefactPose, ToolOffset, artefact_pose
from measurement.spheres.recipe import SphereTargetParams

STAGES = ("outlines", "centres", "identify", "calibration", "pose")  # of measure_set


@dataclass(frozen=True, eq=False)
class ViewCones:
    """One view's outlines, each with its cone or why it measures nothing."""

    outlines: tuple[Outline, ...]
    cones: tuple[Cone | None, ...]
    problems: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class SphereReport:
    """An identified sphere (index into the artefact) or a rejected one (index None where
    it was not identified), its measurement and why it was left out of the pose."""

    index: int | None
    sphere: MeasuredSphere
    coverage: Mapping[str, float]
    problem: str = ""


@dataclass(frozen=True, eq=False)
class SetResult:
    """The pose and the identified spheres used (``used``: indices into ``spheres``), every
    view's cones, the warnings (degraded, inflated u)."""

    pose: ArtefactPose
    spheres: tuple[SphereReport, ...]
    used: tuple[int, ...]
    views: Mapping[str, ViewCones]
    rays_check: Consistency
    limb_shift_mm: float = 0.0
    warnings: tuple[str, ...] = field(default=())

    def identified(self) -> list[tuple[int, MeasuredSphere]]:
        """The spheres the pose was fitted to, in its order: artefact index and sphere."""
        out = []
        for i in self.used:
            k = self.spheres[i].index
            if k is not None:
                out.append((k, self.spheres[i].sphere))
        return out


def view_cones(grey: np.ndarray, camera: PosedCamera, min_coverage: float) -> ViewCones:
    found = tuple(outlines(grey))
    cones: list[Cone | None] = []
    problems = []
    for o in found:
        if o.coverage < min_coverage:
            cones.append(None)
            problems.append(
                f"only {100 * o.coverage:.0f} % of the outline seen ({o.blocked_by}): not measured"
            )
            continue
        try:
            cones.append(fit_cone(o.points, camera[0]))
            problems.append("")
        except DegenerateFit as exc:
            cones.append(None)
            problems.append(str(exc))
    return ViewCones(found, tuple(cones), tuple(problems))


def _tracks(
    views: Mapping[str, ViewCones], cameras: Mapping[str, PosedCamera]
) -> list[tuple[MeasuredSphere, dict[str, float]]]:
    usable = {r: [c for c in v.cones if c is not None] for r, v in views.items()}
    index = {r: [k for k, c in enumerate(v.cones) if c is not None] for r, v in views.items()}
    out = []
    for track in match(usable, cameras):
        cones = {r: usable[r][n] for r, n in track.cones.items()}
        try:
            sphere = measure_sphere(cones, cameras)
        except MeasurementError:
            continue
        coverage = {  # in the views' order
            r: views[r].outlines[index[r][track.cones[r]]].coverage
            for r in views
            if r in track.cones
        }
        out.append((sphere, coverage))
    return out


def _by_position(
    ident: Identification,
    centres: np.ndarray,
    diameters: np.ndarray,
    art: SphereArtefact,
    params: SphereTargetParams,
) -> list[int | None]:
    """The identification's labels, and for a measured sphere it left out because its
    diameter does not fit the artefact sphere it sits on (a free one), that sphere: so that
    it is reported with its wrong diameter rather than as not seen (and stays out of the
    pose, which a diameter out of tolerance refuses)."""
    labels = list(ident.sphere)
    mapped = art.centres @ ident.R_measured_artefact.T + ident.t_measured_artefact
    for i, k in enumerate(labels):
        if k is not None:
            continue
        gaps = np.linalg.norm(mapped - centres[i], axis=1)
        j = int(np.argmin(gaps))
        misfit = abs(diameters[i] - art.diameters[j]) > params.diameter_tolerance_mm
        if gaps[j] < params.length_tolerance_mm and misfit and j not in labels:
            labels[i] = j
    return labels


def limb_shift(spheres: Sequence[MeasuredSphere], nominal: np.ndarray) -> float:
    """How far inside its true silhouette the edge lies on average, mm at the sphere: half
    the measured diameters' shortfall against the artefact's (CMM) diameters.

    A matt sphere darkens towards its limb, most on the side away from the light, and the
    half level of a darkened edge lies inside the silhouette: the edges move inwards by
    unequal amounts around the outline, which moves the centre towards the light by up to
    the mean inward shift, alike for every sphere (one light). That shift does not show in
    the spheres' residuals, so its share of u (uniform within +-limb_shift, the same for
    all spheres) comes from the diameters (Mitsuba: 0.23-0.28 mm short, centres 0.07 mm
    off along the light; the own renderer: 0.06 mm short)."""
    measured = np.array([s.diameter for s in spheres])
    return float(np.mean(nominal - measured) / 2)


def measure_set(
    frames: Mapping[str, np.ndarray],
    cameras: Mapping[str, PosedCamera],
    params: SphereTargetParams,
    calibration: tuple[tuple[str, ...], np.ndarray | None],
    clock: StageClock,
    stage: str,
) -> SetResult:
    """frames and cameras by role (the rig's reference first)."""
    art = params.artefact
    with clock.stage(f"{stage}.outlines"):
        views = {
            r: view_cones(to_grey(frames[r]), cameras[r], params.min_coverage) for r in params.roles
        }
    with clock.stage(f"{stage}.centres"):
        tracks = _tracks(views, cameras)
    if len(tracks) < 3:
        seen = ", ".join(f"{r}: {sum(c is not None for c in v.cones)}" for r, v in views.items())
        raise MeasurementError(
            f"{len(tracks)} spheres seen by two or more cameras (outlines measured per view: "
            f"{seen}); the pose needs 3"
        )
    with clock.stage(f"{stage}.identify"):
        centres = np.array([s.centre for s, _ in tracks])
        diameters = np.array([s.diameter for s, _ in tracks])
        ident = identify(
            centres, diameters, art, params.length_tolerance_mm, params.diameter_tolerance_mm
        )
    labels = _by_position(ident, centres, diameters, art, params)
    reports = []
    for (sphere, coverage), k in zip(tracks, labels, strict=True):
        problem = ""
        if k is None:
            problem = "not a sphere of the artefact (no identity fits it)"
        elif abs(sphere.diameter - art.diameters[k]) > params.diameter_tolerance_mm:
            problem = (
                f"diameter {sphere.diameter:.2f} mm, the artefact's sphere "
                f"{art.ids[k]} is {art.diameters[k]:.2f} mm"
            )
        reports.append(SphereReport(k, sphere, coverage, problem))
    used = tuple(i for i, r in enumerate(reports) if r.index is not None and not r.problem)
    if len(used) < 3:
        raise MeasurementError(
            f"{len(used)} spheres identified with their artefact's diameter; the pose needs 3"
        )
    spheres = [reports[i].sphere for i in used]
    rays = Consistency(
        "the cones' centre images across the views",
        sum(s.chi2 for s in spheres),
        sum(s.dof for s in spheres),
    )
    noise = np.stack([s.covariance for s in spheres]) * rays.factor**2
    with clock.stage(f"{stage}.calibration"):
        names, C = calibration
        share = (
            None
            if C is None
            else centres_share(
                [{r: c.points for r, c in s.cones.items()} for s in spheres], cameras, names, C
            )
        )
    with clock.stage(f"{stage}.pose"):
        indices = [k for i in used if (k := reports[i].index) is not None]
        limb = limb_shift(spheres, art.diameters[indices])
        pose = artefact_pose(
            art.centres[indices],
            np.array([s.centre for s in spheres]),
            noise,
            share,
            params.reference_u_mm,
            ToolOffset.of(params.tool_offset_mm, params.tool_rotation_deg),
            abs(limb) / np.sqrt(3),
        )
    warnings = [w for w in (rays.warning(), pose.consistency.warning()) if w]
    if len(used) < params.min_spheres:
        warnings.insert(
            0,
            f"degraded: {len(used)} spheres used, the recipe asks for {params.min_spheres}",
        )
    return SetResult(pose, tuple(reports), used, views, rays, limb, tuple(warnings))
