"""planar_gauge: lengths, diameters, angles and form of backlit parts on a calibrated plane
(paper 001).

Stages: stack the frames -> Gaussian pre-filter -> pixel contours (Otsu) -> normals from the
Kroon kernel, zero-phase filtered along each contour -> the contour pixels inside each
measuring region (given in mm on the plane at part height) -> logistic subpixel edges on the
stacked, unfiltered image -> back-projection to Z = part height -> line / circle fits with
outlier rejection -> dimensions with standard uncertainties from the fits and the
calibration's covariance.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

import cv2
import numpy as np
from annotated_types import Ge, Gt, Interval, Len

from measurement.camera import (
    Calibration,
    CameraIntrinsics,
    PlanePose,
    image_to_plane,
    plane_to_image,
)
from measurement.consistency import Consistency
from measurement.edges import LOGISTIC_TO_GAUSS_SIGMA, refine_edge_points
from measurement.errors import InvalidInput, PatternNotFound
from measurement.fitting import fit_circle
from measurement.gauging import (
    FORM_KINDS,
    ROUND_KINDS,
    Circle,
    DimensionKind,
    Edge,
    Line,
    check_dimension,
    dimension,
    fit_edge,
    fit_uncertainty,
    form_error,
    oriented,
    with_position_floor,
)
from measurement.images import to_display_bgr, to_grey
from measurement.orientation import contour_normals
from measurement.pipelines.base import (
    FeatureSpec,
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
from measurement.scene import Scene3D, SceneCamera, SceneCurve, ScenePlane, ScenePoints
from measurement.uncertainty import calibration_uncertainty

# Type B: a straight edge's position still errs by this much once noise is gone (the pixel
# grid's phase against the edge model; `python -m bench planar` measures it on rendered edges).
EDGE_SYSTEMATIC_PX = 0.004
REPEAT_CHECK = "the stack's two halves (even and odd frames: their dimensions' differences)"
MIN_EDGE_POINTS = 10
MIN_CONTOUR_PX = 20  # shorter contours are specks of dust or noise


@dataclass(frozen=True)
class Region:
    """A measuring region on the plane at part height, in mm of the reference-plane frame.

    rectangle: ``size_mm`` (length along ``angle_deg``, width across) about ``centre_mm``; the
    one straight edge crossing it is fitted with a line, oriented along ``angle_deg``.
    annulus: the ring ``radius_mm`` +- ``band_mm`` about ``centre_mm``; its edge is fitted
    with a circle.
    """

    name: Annotated[str, Len(1, 64)]
    shape: Literal["rectangle", "annulus"]
    centre_mm: tuple[float, float]
    size_mm: tuple[Annotated[float, Gt(0)], Annotated[float, Gt(0)]] | None = None
    angle_deg: float = 0.0
    radius_mm: Annotated[float, Gt(0)] | None = None
    band_mm: Annotated[float, Gt(0)] | None = None

    def __post_init__(self) -> None:
        if self.shape == "rectangle" and self.size_mm is None:
            raise InvalidInput(f"rectangle region '{self.name}' needs size_mm (length, width)")
        if self.shape == "annulus" and (self.radius_mm is None or self.band_mm is None):
            raise InvalidInput(f"annulus region '{self.name}' needs radius_mm and band_mm")
        if self.shape == "annulus" and self.ring[1] >= self.ring[0]:
            raise InvalidInput(f"annulus region '{self.name}': band_mm must be below radius_mm")

    @property
    def ring(self) -> tuple[float, float]:
        """An annulus's (radius_mm, band_mm), both given (checked on construction)."""
        assert self.radius_mm is not None and self.band_mm is not None
        return self.radius_mm, self.band_mm

    @property
    def sides(self) -> tuple[float, float]:
        """A rectangle's (length, width) mm, given (checked on construction)."""
        assert self.size_mm is not None
        return self.size_mm

    @property
    def edge_shape(self) -> Literal["line", "circle"]:
        return "line" if self.shape == "rectangle" else "circle"

    @property
    def axis(self) -> np.ndarray:
        a = np.deg2rad(self.angle_deg)
        return np.array([np.cos(a), np.sin(a)])

    def contains(self, points_mm: np.ndarray) -> np.ndarray:
        """(N,) bool: which plane points (N, 2) lie inside."""
        d = points_mm - np.asarray(self.centre_mm)
        if self.shape == "annulus":
            radius, band = self.ring
            return np.abs(np.hypot(d[:, 0], d[:, 1]) - radius) <= band
        along = d @ self.axis
        across = d @ np.array([-self.axis[1], self.axis[0]])
        length, width = self.sides
        return (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)

    def outline(self) -> np.ndarray:
        """(K, 2) mm polygon (closed by repetition) for drawing."""
        c = np.asarray(self.centre_mm)
        if self.shape == "annulus":
            t = np.linspace(0, 2 * np.pi, 181)
            ring = np.column_stack([np.cos(t), np.sin(t)])
            radius, band = self.ring
            return np.vstack([c + (radius + band) * ring, c + (radius - band) * ring[::-1]])
        length, width = self.sides
        n = np.array([-self.axis[1], self.axis[0]])
        corners = [
            (sx * length / 2) * self.axis + (sy * width / 2) * n
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))
        ]
        return c + np.array(corners)


@dataclass(frozen=True)
class Measurement:
    """One dimension to report: stored as feature ``feature``, of ``kind``, from the edges of
    the named regions (distance: two regions; angle: two rectangles; straightness: one
    rectangle; diameter, radius, centre_x, centre_y, roundness: one annulus)."""

    feature: Annotated[str, Len(1, 64)]
    kind: DimensionKind
    regions: tuple[str, ...]

    @property
    def unit(self) -> str:
        return "deg" if self.kind == "angle" else "mm"


@dataclass(frozen=True)
class PlanarGaugeParams:
    """Recipe parameters.

    part_height_mm: height of the measured edges above the reference plane (the paper's
    dz - dh once the target thickness is in the calibration), with its standard uncertainty.
    prefilter_sigma_px: Gaussian pre-filter for the pixel contours and their normals; the
    subpixel fit uses the stacked, unfiltered frames (the logistic fit is already at the
    noise bound, and filtering would shift curved edges). roundness_cutoff_upr,
    straightness_cutoff_mm: the Gaussian profile filters form is evaluated through
    (ISO 12181-2: undulations per revolution; ISO 12780-2: cut-off wavelength).
    """

    regions: Annotated[tuple[Region, ...], Len(1, 64)]
    measurements: Annotated[tuple[Measurement, ...], Len(1, 64)]
    part_height_mm: Annotated[float, Ge(0)] = 0.0
    part_height_uncertainty_mm: Annotated[float, Ge(0)] = 0.0
    prefilter_sigma_px: Annotated[float, Interval(ge=0, le=5)] = 1.0
    profile_half_length_px: Annotated[int, Interval(ge=4, le=30)] = 8
    roundness_cutoff_upr: Annotated[int, Interval(ge=5, le=1500)] = 50
    straightness_cutoff_mm: Annotated[float, Interval(gt=0, le=100)] = 2.5

    def __post_init__(self) -> None:
        by_name = {r.name: r for r in self.regions}
        if len(by_name) != len(self.regions):
            raise InvalidInput("region names must be unique")
        if len({m.feature for m in self.measurements}) != len(self.measurements):
            raise InvalidInput("measurement feature names must be unique")
        for m in self.measurements:
            unknown = [r for r in m.regions if r not in by_name]
            if unknown:
                raise InvalidInput(f"measurement '{m.feature}' names unknown regions {unknown}")
            check_dimension(m.kind, [by_name[r].edge_shape for r in m.regions])


def features_of(params: PlanarGaugeParams) -> Mapping[str, FeatureSpec]:
    return {
        m.feature: FeatureSpec(m.unit, f"{m.kind} of {' and '.join(m.regions)}")
        for m in params.measurements
    }


@dataclass(frozen=True, eq=False)
class RegionEdge:
    """A region's subpixel edge points (N, 2) px, the inliers of its fit (N,), and the fit:
    its covariance with the stated Type B per edge (edge), and without it (random)."""

    points_px: np.ndarray
    inliers: np.ndarray
    edge: Edge
    random: Edge


def stack_frames(images: Sequence[InputImage], camera: CameraIntrinsics) -> np.ndarray:
    """The mean (H, W) float64 of the frames (noise falls as 1/sqrt(N); no alignment: the
    part and camera are still)."""
    total = np.zeros((camera.height, camera.width))
    for image in images:
        grey = to_grey(image.pixels()).astype(np.float64)
        check_image_size(image, grey, camera)
        total += grey
    return total / len(images)


def contour_pixels(filtered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel contours of the Otsu-thresholded image and their normals: (N, 2) px, (N, 2)."""
    g8 = cv2.normalize(filtered, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    _, mask = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    # every boundary (outer and hole), since the part sits inside the backlight's frame
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    pts, normals = [], []
    for c in contours:
        if len(c) < MIN_CONTOUR_PX:
            continue
        c = c.reshape(-1, 2)
        pts.append(c)
        normals.append(contour_normals(filtered, c, closed=True))
    if not pts:
        raise PatternNotFound("no edges found: is the backlight on and the part in view?")
    return np.vstack(pts).astype(np.float64), np.vstack(normals)


def edge_contours(stacked: np.ndarray, params: PlanarGaugeParams) -> tuple[np.ndarray, np.ndarray]:
    """The pixel contours (N, 2) px of the pre-filtered stack and their normals (N, 2)."""
    filtered = (
        cv2.GaussianBlur(stacked, (0, 0), params.prefilter_sigma_px)
        if params.prefilter_sigma_px > 0
        else stacked
    )
    return contour_pixels(filtered)


def locate_edges(
    stacked: np.ndarray,
    params: PlanarGaugeParams,
    camera: CameraIntrinsics,
    plane: PlanePose,
    contours: tuple[np.ndarray, np.ndarray] | None = None,
    systematic: bool = True,
) -> dict[str, RegionEdge]:
    """Each region's subpixel edge and fit; PatternNotFound names a region without an edge.

    contours: the stack's pixel contours and normals where already found (edge_contours);
    systematic: add the stated Type B per edge (EDGE_SYSTEMATIC_PX) to the fit's covariance.
    """
    px, normals = contours if contours is not None else edge_contours(stacked, params)
    at_height = plane.raised(params.part_height_mm)
    on_plane = image_to_plane(px, camera, at_height)
    out = {}
    for region in params.regions:
        inside = region.contains(on_plane)
        if inside.sum() < MIN_EDGE_POINTS:
            raise PatternNotFound(
                f"region '{region.name}' holds {int(inside.sum())} edge pixels (at least "
                f"{MIN_EDGE_POINTS} needed): is the part in place, and the region on its edge?"
            )
        found = refine_edge_points(
            stacked, px[inside], normals[inside], params.profile_half_length_px
        )
        if found.valid.sum() < MIN_EDGE_POINTS:
            raise PatternNotFound(
                f"region '{region.name}': only {int(found.valid.sum())} of {int(inside.sum())} "
                "edge profiles show a clean edge (out of focus, or another edge nearby?)"
            )
        pts = found.points[found.valid]
        if region.shape == "annulus":
            pts = _undo_blur_curvature(pts, found.width[found.valid])
        edge, inliers = fit_edge(image_to_plane(pts, camera, at_height), region.edge_shape)
        if isinstance(edge, Line):
            edge = oriented(edge, region.axis)
        floored = with_position_floor(edge, EDGE_SYSTEMATIC_PX * _mm_per_px(camera, at_height))
        out[region.name] = RegionEdge(pts, inliers, floored if systematic else edge, edge)
    return out


def split_half_check(
    images: Sequence[InputImage],
    params: PlanarGaugeParams,
    camera: CameraIntrinsics,
    plane: PlanePose,
    contours: tuple[np.ndarray, np.ndarray],
) -> Consistency | None:
    """The stack's own repeatability against the fits' u: the dimensions measured on the even
    and on the odd frames alone differ, for each measurement but form, by noise whose
    variance the two halves' fits state (the Type B per edge, the same in both, cancels).
    None for fewer than 2 frames."""
    if len(images) < 2:
        return None
    chi2, dof = 0.0, 0
    halves = []
    for half in (images[0::2], images[1::2]):
        edges = locate_edges(stack_frames(half, camera), params, camera, plane, contours, False)
        fitted = {name: f.edge for name, f in edges.items()}
        halves.append(
            [
                (
                    dimension(m.kind, [fitted[r] for r in m.regions]),
                    fit_uncertainty(m.kind, [fitted[r] for r in m.regions]),
                )
                for m in params.measurements
            ]
        )
    for m, (a, ua), (b, ub) in zip(params.measurements, *halves, strict=True):
        if m.kind in FORM_KINDS or not ua > 0 or not ub > 0:
            continue
        chi2 += (a - b) ** 2 / (ua**2 + ub**2)
        dof += 1
    return Consistency(REPEAT_CHECK, chi2, dof) if dof else None


def _mm_per_px(camera: CameraIntrinsics, plane: PlanePose) -> float:
    """Millimetres on the plane per pixel near the image centre."""
    distance = abs((-plane.R_cam_plane.T @ plane.t_cam_plane)[2])
    return float(distance / camera.camera_matrix[0, 0])


def _undo_blur_curvature(points_px: np.ndarray, width_px: np.ndarray) -> np.ndarray:
    """Move points of a curved edge outwards by sigma^2 / (2 r): a blurred disk's half-level
    contour lies that far inside its true edge (r: radius of curvature in pixels)."""
    rough = fit_circle(points_px)
    centre, radius = rough.centre, rough.radius
    sigma = np.median(width_px) * LOGISTIC_TO_GAUSS_SIGMA
    d = points_px - centre
    return points_px + d / np.linalg.norm(d, axis=1, keepdims=True) * (sigma**2 / (2 * radius))


def dimensions(params: PlanarGaugeParams, edges: Mapping[str, Edge]) -> np.ndarray:
    """(M,) values of the recipe's measurements."""
    return np.array([dimension(m.kind, [edges[r] for r in m.regions]) for m in params.measurements])


def run(
    images: Sequence[InputImage],
    calibration: Calibration | None,
    params: PlanarGaugeParams,
    progress: Progress,
) -> PipelineResult:
    if calibration is None:
        raise InvalidInput("planar_gauge needs a calibration with a reference plane")
    roles = {i.role for i in images}
    if len(roles) != 1:
        raise InvalidInput(f"planar_gauge takes frames of one camera, got roles {sorted(roles)}")
    role = images[0].role
    camera, plane = calibration.camera(role), calibration.reference_plane(role)
    clock = StageClock(progress, ["stack", "edges", "fit", "repeat", "uncertainty", "overlay"])
    with clock.stage("stack"):
        stacked = stack_frames(images, camera)
    with clock.stage("edges"):
        contours = edge_contours(stacked, params)
        found = locate_edges(stacked, params, camera, plane, contours)
    with clock.stage("fit"):
        edges = {name: f.edge for name, f in found.items()}
        values = dimensions(params, edges)
        u_fit = np.array(
            [fit_uncertainty(m.kind, [edges[r] for r in m.regions]) for m in params.measurements]
        )
    with clock.stage("repeat"):
        repeat = split_half_check(images, params, camera, plane, contours)
        if repeat is not None:  # its factor scales the random part, not the Type B
            random = {name: f.random for name, f in found.items()}
            u_random = np.array(
                [
                    fit_uncertainty(m.kind, [random[r] for r in m.regions])
                    for m in params.measurements
                ]
            )
            u_b2 = np.maximum(u_fit**2 - u_random**2, 0.0)
            u_fit = np.sqrt((repeat.factor * u_random) ** 2 + u_b2)

    def evaluate(cam: CameraIntrinsics, measuring: PlanePose) -> np.ndarray:
        refit = {}
        for region in params.regions:
            f = found[region.name]
            e, _ = fit_edge(
                image_to_plane(f.points_px[f.inliers], cam, measuring), region.edge_shape
            )
            refit[region.name] = oriented(e, region.axis) if isinstance(e, Line) else e
        return dimensions(params, refit)

    with clock.stage("uncertainty"):
        u_cal, with_cov = calibration_uncertainty(
            evaluate, camera, plane, params.part_height_mm, params.part_height_uncertainty_mm
        )
    at_height = plane.raised(params.part_height_mm)
    with clock.stage("overlay"):
        overlay = draw_overlay(stacked, params, found, values, camera, at_height)
    progress(1.0, "done")
    scope = (
        "edge fits, calibration covariance and part height"
        if with_cov
        else "edge fits and part height (the calibration carries no covariance)"
    )
    bores = _bores(stacked, params, edges, camera, at_height)
    warnings = _straddle_warnings(params, edges, camera, plane, bores)
    features = []
    for m, v, uf, uc in zip(params.measurements, values, u_fit, u_cal, strict=True):
        form = None
        if m.kind in FORM_KINDS:
            f = found[m.regions[0]]
            cutoff = (
                params.roundness_cutoff_upr
                if m.kind == "roundness"
                else params.straightness_cutoff_mm
            )
            form = form_error(
                f.edge, image_to_plane(f.points_px[f.inliers], camera, at_height), cutoff
            )
            v, uf = form.value, form.uncertainty
        details: dict[str, float | str] = {
            "edge_points": float(sum(found[r].inliers.sum() for r in m.regions)),
            "rejected_points": float(sum((~found[r].inliers).sum() for r in m.regions)),
            "u_fit": float(uf),
            "u_calibration": float(uc),
            "frames": float(len(images)),
            "uncertainty_scope": scope,
        }
        if form is not None:
            details["form_filtered_pv"] = form.filtered_pv
            details["form_noise_pv"] = form.noise_pv
            details["form_filter"] = (
                f"Gaussian, {params.roundness_cutoff_upr} UPR (ISO 12181-2)"
                if m.kind == "roundness"
                else f"Gaussian, cut-off {params.straightness_cutoff_mm} mm (ISO 12780-2)"
            )
        if repeat is not None and m.kind not in FORM_KINDS:
            details["repeat_birge_ratio"] = repeat.birge_ratio
            if (why := repeat.warning()) is not None:
                details["u_inflation"] = repeat.factor
                warnings[m.feature] = "; ".join(w for w in (warnings.get(m.feature), why) if w)
        if m.feature in warnings:
            details["warning"] = warnings[m.feature]
        features.append(
            MeasuredFeature(
                m.feature,
                float(v),
                m.unit,
                float(np.hypot(uf, uc)),
                details,
                natural_zero=m.kind in FORM_KINDS,
            )
        )
    scene = build_scene(params, found, camera, plane, role)
    return PipelineResult(
        features=tuple(features), overlays=(overlay,), stage_ms=clock.ms, scene=scene
    )


def build_scene(
    params: PlanarGaugeParams,
    found: Mapping[str, RegionEdge],
    camera: CameraIntrinsics,
    plane: PlanePose,
    role: str,
) -> Scene3D:
    """Edge points and fitted edges at part height in the reference-plane frame, the plane
    and the camera; each edge belongs to the first measurement that uses its region."""
    camera_centre = -plane.R_cam_plane.T @ plane.t_cam_plane  # in the plane frame
    z = float(np.sign(camera_centre[2]) * params.part_height_mm)  # part height, camera side
    measuring = plane.raised(params.part_height_mm)
    owner = {
        r.name: next((m.feature for m in params.measurements if r.name in m.regions), None)
        for r in params.regions
    }
    points, curves = [], []
    for region in params.regions:
        f = found[region.name]
        on_plane = image_to_plane(f.points_px[f.inliers], camera, measuring)
        points.append(ScenePoints(region.name, _at(on_plane, z), owner[region.name]))
        curves.append(
            SceneCurve(region.name, _at(_edge_curve(f.edge, region), z), owner[region.name])
        )
    everything = np.vstack([p.points for p in points])
    centre = np.array([*everything[:, :2].mean(axis=0), 0.0])
    extent = np.ptp(everything[:, :2], axis=0) + 20.0
    return Scene3D(
        frame="reference plane",
        points=tuple(points),
        curves=tuple(curves),
        planes=(ScenePlane("reference plane", centre, np.array([0.0, 0.0, 1.0]), tuple(extent)),),
        cameras=(
            SceneCamera(
                role,
                plane.R_cam_plane.T,
                camera_centre,
                camera.camera_matrix,
                camera.width,
                camera.height,
            ),
        ),
    )


def _at(points_mm: np.ndarray, z: float) -> np.ndarray:
    """Plane points (N, 2) -> (N, 3) at height coordinate z."""
    return np.column_stack([points_mm, np.full(len(points_mm), z)])


def _bores(
    stacked: np.ndarray,
    params: PlanarGaugeParams,
    edges: Mapping[str, Edge],
    camera: CameraIntrinsics,
    measuring: PlanePose,
) -> set[str]:
    """The annulus regions whose circle is a bore (the backlight shows inside it), not a
    boss (a cylinder, dark inside)."""
    level = 0.5 * (np.percentile(stacked, 5) + np.percentile(stacked, 95))
    out = set()
    for region in params.regions:
        edge = edges[region.name]
        if isinstance(edge, Circle):
            x, y = np.round(plane_to_image(edge.centre[None], camera, measuring)[0]).astype(int)
            inside = 0 <= y < stacked.shape[0] and 0 <= x < stacked.shape[1]
            if inside and stacked[y, x] > level:
                out.add(region.name)
    return out


def _straddle_warnings(
    params: PlanarGaugeParams,
    edges: Mapping[str, Edge],
    camera: CameraIntrinsics,
    plane: PlanePose,
    bores: set[str],
) -> dict[str, str]:
    """Paper 001's limit: a non-telecentric lens sees a part's side wall unless the camera
    axis lies between the measured edges; a distance between lines that does not straddle the
    point below the camera is then biased by the wall, and so is a boss's circle that does
    not hold that point. A bore shows its far wall from anywhere but its own axis: the edge
    there follows the wall's bottom rim, inside the top rim by about h d / Z (h the part's
    height, d the bore's distance from the point below the camera, Z the camera's height)."""
    camera_centre = -plane.R_cam_plane.T @ plane.t_cam_plane
    foot, height = camera_centre[:2], abs(camera_centre[2])
    out = {}
    for m in params.measurements:
        for name in m.regions:
            c = edges[name]
            if not isinstance(c, Circle):
                continue
            offset = float(np.linalg.norm(foot - c.centre))
            if name in bores and params.part_height_mm * offset / height > 1e-3:
                out[m.feature] = (
                    f"a bore seen {offset:.0f} mm off its axis: its far wall shows, and the edge "
                    f"there lies about {params.part_height_mm * offset / height:.3f} mm inside "
                    "its top rim; measure bores on the camera's axis or with a telecentric lens"
                )
            elif name not in bores and offset > c.radius:
                out[m.feature] = (
                    "the point below the camera lies outside the circle: the cylinder's side "
                    "wall is seen there and the edge follows its bottom rim; move the part "
                    "under the camera"
                )
        if m.feature in out:
            continue
        if m.kind != "distance":
            continue
        lines = [e for e in (edges[r] for r in m.regions) if isinstance(e, Line)]
        if len(lines) == 2:
            sides = [np.sign((foot - ln.point) @ ln.normal) for ln in lines]
            centre_sides = [
                np.sign((lines[1 - i].point - ln.point) @ ln.normal) for i, ln in enumerate(lines)
            ]
            if any(s != c for s, c in zip(sides, centre_sides, strict=True)):
                out[m.feature] = (
                    "the point below the camera is not between the two edges: the part's side "
                    "wall may be seen; move the part under the camera"
                )
    return out


def draw_overlay(
    stacked: np.ndarray,
    params: PlanarGaugeParams,
    found: Mapping[str, RegionEdge],
    values: np.ndarray,
    camera: CameraIntrinsics,
    measuring: PlanePose,
) -> Overlay:
    """Regions (blue), edge points used (green) and rejected (red), fitted edges (yellow) and
    the values, cropped to the regions with a margin."""
    canvas = to_display_bgr(
        np.clip(stacked, 0, 255).astype(np.uint8) if stacked.max() <= 255 else stacked
    )
    shift = 4
    outlines = [plane_to_image(r.outline(), camera, measuring) for r in params.regions]
    for px in outlines:
        pts = np.round(px * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [pts], False, (255, 128, 0), 1, cv2.LINE_AA, shift)
    h, w = canvas.shape[:2]
    for region in params.regions:
        f = found[region.name]
        xs = np.clip(np.round(f.points_px[:, 0]).astype(int), 0, w - 1)
        ys = np.clip(np.round(f.points_px[:, 1]).astype(int), 0, h - 1)
        canvas[ys[f.inliers], xs[f.inliers]] = (0, 200, 0)
        canvas[ys[~f.inliers], xs[~f.inliers]] = (0, 0, 255)
        curve = _edge_curve(f.edge, region)
        pts = np.round(plane_to_image(curve, camera, measuring) * (1 << shift)).astype(np.int32)
        cv2.polylines(canvas, [pts.reshape(-1, 1, 2)], False, (0, 220, 255), 1, cv2.LINE_AA, shift)
    everything = np.vstack(outlines)
    x0, y0 = np.maximum(np.floor(everything.min(axis=0)).astype(int) - 60, 0)
    x1, y1 = np.minimum(np.ceil(everything.max(axis=0)).astype(int) + 60, [w, h])
    crop = np.ascontiguousarray(canvas[y0:y1, x0:x1])
    for k, (m, v) in enumerate(zip(params.measurements, values, strict=True)):
        text = f"{m.feature} = {v:.4f} {m.unit}"
        cv2.putText(
            crop, text, (10, 24 + 22 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA
        )
        cv2.putText(
            crop,
            text,
            (10, 24 + 22 * k),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (0, 220, 255),
            1,
            cv2.LINE_AA,
        )
    return Overlay(name="planar_overlay.png", image=crop)


def _edge_curve(edge: Edge, region: Region) -> np.ndarray:
    """(K, 2) mm points of a fitted edge across its region, for drawing."""
    if isinstance(edge, Circle):
        t = np.linspace(0, 2 * np.pi, 361)
        return edge.centre + edge.radius * np.column_stack([np.cos(t), np.sin(t)])
    half = 0.5 * max(region.sides)
    s = np.linspace(-half, half, 2)
    return edge.point + s[:, None] * edge.direction


PIPELINE = register(
    Pipeline(
        name="planar_gauge",
        version="1.0",
        summary="Distances, diameters, angles and form of backlit parts on a calibrated plane "
        "(paper 001), from one or more stacked frames of one camera.",
        params_type=PlanarGaugeParams,
        run=run,
        features={
            kind: FeatureSpec("deg" if kind == "angle" else "mm", f"{kind} (named by the recipe)")
            for kind in ("distance", "angle", "straightness", *ROUND_KINDS)
        },
        features_of=features_of,
        needs=Needs(calibration=frozenset({"intrinsics", "reference_plane"}), images=(1, 64)),
    )
)
