"""A flange job as the 3D view shows it, in the rig frame: each frame's ring edge points on
the fitted plane, the fitted circles, the flange plane, the normal as an arrow and a frame
at the centre, the approach's trajectory, and both cameras."""

from collections.abc import Sequence

import numpy as np

from measurement.camera import undistort_points
from measurement.flange.circle3d import PosedCamera, RingView, tangent_basis
from measurement.flange.pose import FlangePose
from measurement.pose import camera_centre
from measurement.scene import (
    Scene3D,
    SceneCamera,
    SceneCurve,
    SceneFrame,
    ScenePlane,
    ScenePoints,
    SceneTrajectory,
)

SEGMENTS = 120


def _on_plane(view: RingView, pose: FlangePose, points_px: np.ndarray) -> np.ndarray:
    """Edge points (N, 2) of a view, back-projected onto the pose's plane (rig frame)."""
    cam, R, t = view.camera
    xy = undistort_points(points_px, cam)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ R  # R^T ray: rig-frame directions
    origin = -R.T @ t
    s = ((pose.centre - origin) @ pose.normal) / (rays @ pose.normal)
    return origin + s[:, None] * rays


def _circle(pose: FlangePose, radius: float) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, SEGMENTS + 1)
    u, v = tangent_basis(pose.normal)
    return pose.centre + radius * (np.outer(np.cos(a), u) + np.outer(np.sin(a), v))


def _frame(pose: FlangePose, name: str, axis_mm: float) -> SceneFrame:
    u, v = tangent_basis(pose.normal)
    return SceneFrame(name, np.column_stack([u, v, pose.normal]), pose.centre, axis_mm)


def flange_scene(
    poses: Sequence[tuple[int, FlangePose, tuple[RingView, ...]]],
    trajectory: np.ndarray | None,
    cameras: Sequence[tuple[str, PosedCamera]],
) -> Scene3D:
    """The scene of the measured frames (frame number, pose, the views of its 3D circle), the
    smoothed centres (K, 3) of a sequence, and the rig's cameras."""
    points, curves, planes, frames = [], [], [], []
    last = len(poses) - 1
    for i, (k, pose, views) in enumerate(poses):
        outer = float(pose.radii[1]) if pose.radii is not None else 125.0
        tag = f"frame {k}" if len(poses) > 1 else "ring"
        for view in views:
            for name, contour in (("inner", view.inner), ("outer", view.outer)):
                if i == last:  # edge points of the last frame only: a sequence stays legible
                    # no feature: the circles carry the diameters' labels, one label at the
                    # centre (the seen arcs' points would place a second one beside it)
                    on_plane = _on_plane(view, pose, contour.points)
                    points.append(ScenePoints(f"{tag} {name} edge", on_plane))
        if pose.radii is not None:
            for name, r in zip(("inner", "outer"), pose.radii, strict=True):
                feature = "inner_diameter" if name == "inner" else "diameter"
                curves.append(SceneCurve(f"{tag} {name} circle", _circle(pose, float(r)), feature))
        curves.append(
            SceneCurve(
                f"{tag} normal",
                # no feature: seen along the cameras' axis its label would sit on the
                # circles'; the tilt is listed with the other features
                np.vstack([pose.centre, pose.centre + 0.8 * outer * pose.normal]),
            )
        )
        frames.append(_frame(pose, f"{tag} pose", 0.3 * outer))
        if i == last:
            planes.append(ScenePlane("flange plane", pose.centre, pose.normal, (3 * outer,) * 2))
    trajectories: tuple[SceneTrajectory, ...] = ()
    if trajectory is not None and len(trajectory) > 1:
        trajectories = (SceneTrajectory("smoothed approach", trajectory, feature="range"),)
    scene_cameras = tuple(
        SceneCamera(role, R.T, camera_centre(R, t), cam.camera_matrix, cam.width, cam.height)
        for role, (cam, R, t) in cameras
    )
    return Scene3D(
        "rig",
        points=tuple(points),
        curves=tuple(curves),
        planes=tuple(planes),
        cameras=scene_cameras,
        frames=tuple(frames),
        trajectories=trajectories,
    )
