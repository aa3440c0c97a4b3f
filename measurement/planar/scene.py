"""The 3D view of a planar_gauge job: edge points and fitted edges at part height in the
reference-plane frame, each edge's form as deviations of sampled points from its fit (the
viewer's exaggeration slider scales them), the plane and the camera."""

from collections.abc import Mapping

import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose
from measurement.gauging import Circle, Edge
from measurement.planar.edges import RegionEdge, edge_curve
from measurement.planar.recipe import PlanarGaugeParams
from measurement.scene import (
    Scene3D,
    SceneCamera,
    SceneCurve,
    SceneDeviation,
    ScenePlane,
    ScenePoints,
)

FORM_SAMPLES = 12  # deviations drawn per edge: enough to see its form, few enough to read


def build_scene(
    params: PlanarGaugeParams,
    found: Mapping[str, RegionEdge],
    camera: CameraIntrinsics,
    plane: PlanePose,
    role: str,
) -> Scene3D:
    """Each edge belongs to the first measurement that uses its region."""
    camera_centre = plane.camera_centre
    z = float(np.sign(camera_centre[2]) * params.part_height_mm)  # part height, camera side
    owner = {
        r.name: next((m.feature for m in params.measurements if r.name in m.regions), None)
        for r in params.regions
    }
    points, curves, deviations = [], [], []
    for region in params.regions:
        f = found[region.name]
        used = f.points_mm[f.inliers]
        points.append(ScenePoints(region.name, _at(used, z), owner[region.name]))
        curves.append(
            SceneCurve(region.name, _at(edge_curve(f.edge, region), z), owner[region.name])
        )
        sampled = used[np.linspace(0, len(used) - 1, min(FORM_SAMPLES, len(used))).astype(int)]
        for k, (on_fit, at) in enumerate(zip(_on_fit(f.edge, sampled), sampled, strict=True)):
            name = f"{region.name} form {k:02d}"
            deviations.append(SceneDeviation(name, _at(on_fit[None], z)[0], _at(at[None], z)[0]))
    everything = np.vstack([p.points for p in points])
    centre = np.array([*everything[:, :2].mean(axis=0), 0.0])
    extent = np.ptp(everything[:, :2], axis=0) + 20.0
    return Scene3D(
        frame="reference plane",
        points=tuple(points),
        curves=tuple(curves),
        planes=(ScenePlane("reference plane", centre, np.array([0.0, 0.0, 1.0]), tuple(extent)),),
        deviations=tuple(deviations),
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


def _on_fit(edge: Edge, points_mm: np.ndarray) -> np.ndarray:
    """(N, 2) mm: each point's foot on the fitted line or circle."""
    if isinstance(edge, Circle):
        away = points_mm - edge.centre
        return edge.centre + edge.radius * away / np.linalg.norm(away, axis=1, keepdims=True)
    along = (points_mm - edge.point) @ edge.direction
    return edge.point + np.outer(along, edge.direction)
