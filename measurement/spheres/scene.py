"""A sphere_target job as the 3D view shows it, in the rig frame: the measured spheres (each
carrying its residual feature, so the view colours it by it), the artefact's frame, the TCP's
frame, the path of the TCP over a job's stops, and the cameras with their frusta."""

from collections.abc import Mapping, Sequence

import numpy as np

from measurement.geometry import PosedCamera
from measurement.pose import camera_centre
from measurement.scene import Scene3D, SceneCamera, SceneFrame, SceneSphere, SceneTrajectory
from measurement.spheres.measure import SetResult
from measurement.spheres.recipe import SphereTargetParams


def sphere_scene(
    result: SetResult,
    params: SphereTargetParams,
    cameras: Mapping[str, PosedCamera],
    tcp_path: Sequence[np.ndarray] | None,
) -> Scene3D:
    ids = params.artefact.ids
    spheres = []
    for rep in result.spheres:
        name = ids[rep.index] if rep.index is not None else "unidentified"
        feature = f"sphere_{name}.residual" if rep.index is not None else None
        spheres.append(
            SceneSphere(f"sphere {name}", rep.sphere.centre, rep.sphere.diameter / 2, feature)
        )
    pose = result.pose
    span = float(np.ptp(params.artefact.centres, axis=0).max())
    frames = (
        SceneFrame("artefact", pose.R_rig_art, pose.t_rig_art, 0.25 * span),
        SceneFrame("TCP", pose.R_rig_tcp, pose.tcp[:3], 0.15 * span),
    )
    trajectories: tuple[SceneTrajectory, ...] = ()
    if tcp_path is not None:
        trajectories = (SceneTrajectory("TCP path", np.array(tcp_path)),)
    scene_cameras = tuple(
        SceneCamera(role, R.T, camera_centre(R, t), cam.camera_matrix, cam.width, cam.height)
        for role, (cam, R, t) in cameras.items()
    )
    return Scene3D(
        "rig",
        spheres=tuple(spheres),
        frames=frames,
        cameras=scene_cameras,
        trajectories=trajectories,
    )
