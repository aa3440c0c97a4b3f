"""A stitched hole array as the 3D view shows it, in the part frame: each hole's centre and
its deviation from nominal (coloured by its true position's verdict), its rim circle at the
measured diameter (by the diameter's verdict), the plane of the centres (by flatness) and
the cameras of every stitched station."""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from measurement.camera import CameraIntrinsics
from measurement.errors import DegenerateFit, MeasurementError
from measurement.fitting import fit_plane
from measurement.holes.recipe import HoleArrayParams
from measurement.holes.stitch import Layout, Stitched
from measurement.pipelines.inputs import PosedCamera
from measurement.pose import camera_centre
from measurement.scene import (
    Scene3D,
    SceneCamera,
    SceneCurve,
    SceneDeviation,
    ScenePlane,
    ScenePoints,
)

RIM_SEGMENTS = 72
PLANE_MARGIN_MM = 10.0


@dataclass(frozen=True, eq=False)
class StationCamera:
    """A camera of a stitched station, posed in the part frame:
    x_part = R_part_cam @ x_cam + t_part_cam (mm)."""

    name: str
    R_part_cam: np.ndarray
    t_part_cam: np.ndarray
    intrinsics: CameraIntrinsics


def _centres_normal(centres: np.ndarray) -> np.ndarray:
    """Unit normal of the centres' plane, on the part's +Z side; +Z for fewer than 3 holes
    or holes in a line."""
    try:
        n = fit_plane(centres).normal
    except DegenerateFit:
        return np.array([0.0, 0.0, 1.0])
    return n if n[2] >= 0 else -n


def hole_scene(
    ids: Sequence[str],
    centres: np.ndarray,
    diameters: np.ndarray,
    nominal: np.ndarray,
    cameras: Sequence[StationCamera],
    unmeasured: Mapping[str, np.ndarray] | None = None,
) -> Scene3D:
    """The scene of measured holes ``ids`` with part-frame centres (K, 3), diameters (K,)
    (NaN: not measured) and nominal positions (K, 3); ``unmeasured``: the holes not measured,
    each drawn at its nominal position (3,) and marked by its position feature."""
    normal = _centres_normal(centres)
    u = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    angle = np.linspace(0.0, 2 * np.pi, RIM_SEGMENTS + 1)
    ring = np.outer(np.cos(angle), u) + np.outer(np.sin(angle), v)  # (S + 1, 3) unit circle
    points, curves, deviations = [], [], []
    for h, c, d, n in zip(ids, centres, diameters, nominal, strict=True):
        points.append(ScenePoints(f"hole {h}", c[None], f"hole_{h}.position"))
        deviations.append(SceneDeviation(f"hole {h}", n, c, f"hole_{h}.position"))
        if np.isfinite(d):
            curves.append(SceneCurve(f"hole {h} rim", c + 0.5 * d * ring, f"hole_{h}.diameter"))
    for h, at in (unmeasured or {}).items():  # marked by both its features, one label
        points.append(ScenePoints(f"hole {h} not measured", at[None], f"hole_{h}.position"))
        points.append(ScenePoints(f"hole {h} rim not measured", at[None], f"hole_{h}.diameter"))
    planes: tuple[ScenePlane, ...] = ()
    if len(ids) >= 3:
        reach = np.nanmax(diameters) if np.isfinite(diameters).any() else 0.0
        size = np.ptp(centres @ np.column_stack([u, v]), axis=0) + reach + 2 * PLANE_MARGIN_MM
        planes = (
            ScenePlane("hole centres", centres.mean(axis=0), normal, tuple(size), "flatness"),
        )
    return Scene3D(
        frame="part",
        points=tuple(points),
        curves=tuple(curves),
        planes=planes,
        deviations=tuple(deviations),
        cameras=tuple(
            SceneCamera(
                c.name,
                c.R_part_cam,
                c.t_part_cam,
                c.intrinsics.camera_matrix,
                c.intrinsics.width,
                c.intrinsics.height,
            )
            for c in cameras
        ),
    )


def job_scene(
    layout: Layout,
    params: HoleArrayParams,
    stitched: Stitched | None,
    cameras: tuple[PosedCamera, ...],
) -> Scene3D | None:
    """The 3D view in the part frame: the stitched holes against nominal, their plane, and
    each stitched station's cameras; None where no part frame could be set."""
    if stitched is None:
        return None
    usable = stitched.usable()
    ids = tuple(stitched.ids[k] for k in usable)
    centres = stitched.centres[usable]
    try:
        to_part = params.part_datum(ids)(centres)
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
        {h: p for h, p in zip(layout.ids, layout.positions, strict=True) if h not in ids},
    )
