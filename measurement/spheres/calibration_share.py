"""The calibration's share of the sphere centres' joint covariance.

A bundle-adjusted rig states one joint covariance over every camera's intrinsics and every
further camera's pose; a rig calibrated pair by pair states each pose's covariance with its
own two cameras only, so the cross-terms between the pairs are unknown (taken as zero, and
the result says so). The centres' share is J C J^T, J the centres' derivatives by those
parameters, by central differences of one standard deviation of the whole chain from the
rim points (undistortion, cone axes, triangulation), on every CALIBRATION_STRIDE-th rim
point: the axes move smoothly with the parameters, so a thinned outline gives the same J.
"""

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from measurement.camera import RIG_POSE_PARAMETERS, Calibration
from measurement.geometry import PosedCamera
from measurement.spheres.centres import refit_centres
from measurement.spheres.cone import MIN_POINTS

CALIBRATION_STRIDE = 4


def rig_covariance(
    calibration: Calibration, roles: Sequence[str]
) -> tuple[tuple[str, ...], np.ndarray | None]:
    """Parameter names ("c1.fx", "c2.rx", ...) and their joint covariance: the bundle's, or
    assembled from the cameras' and the poses' own (None where nothing is known)."""
    rig = calibration.rig
    if rig is not None and rig.covariance is not None:
        keep = [i for i, n in enumerate(rig.parameters) if n.split(".", 1)[0] in roles]
        return tuple(rig.parameters[i] for i in keep), rig.covariance[np.ix_(keep, keep)]
    names: list[str] = []
    blocks: list[np.ndarray] = []
    for role in roles:
        cam = calibration.cameras[role]
        if cam.covariance is not None:
            names += [f"{role}.{p}" for p in cam.covariance_params]
            blocks.append(cam.covariance)
    for role in roles:
        pose = calibration.poses.get(role)
        if pose is not None and pose.covariance is not None:
            names += [f"{role}.{p}" for p in RIG_POSE_PARAMETERS]
            blocks.append(pose.covariance[:6, :6])
    if not blocks:
        return (), None
    n = sum(len(b) for b in blocks)
    C = np.zeros((n, n))
    at = 0
    for b in blocks:
        C[at : at + len(b), at : at + len(b)] = b
        at += len(b)
    return tuple(names), C


def _perturbed(
    cameras: Mapping[str, PosedCamera], names: Sequence[str], delta: np.ndarray
) -> dict[str, PosedCamera]:
    out = {}
    for role, (cam, R, t) in cameras.items():
        mine = [
            (n.split(".", 1)[1], d)
            for n, d in zip(names, delta, strict=True)
            if n.startswith(f"{role}.")
        ]
        intr = [(p, d) for p, d in mine if p not in RIG_POSE_PARAMETERS]
        if intr:
            params = tuple(p for p, _ in intr)
            cam = cam.with_parameters(
                params, cam.parameters(params) + np.array([d for _, d in intr])
            )
        pose = dict(mine)
        rvec = cv2.Rodrigues(R)[0].ravel() + [pose.get(p, 0.0) for p in RIG_POSE_PARAMETERS[:3]]
        t = t + np.array([pose.get(p, 0.0) for p in RIG_POSE_PARAMETERS[3:]])
        out[role] = (cam, cv2.Rodrigues(rvec)[0], t)
    return out


def _stride(n: int) -> int:
    """Every CALIBRATION_STRIDE-th of n rim points, but never fewer than a cone needs."""
    return max(1, min(CALIBRATION_STRIDE, n // MIN_POINTS))


def centres_share(
    rims: Sequence[Mapping[str, np.ndarray]],
    cameras: Mapping[str, PosedCamera],
    names: Sequence[str],
    covariance: np.ndarray,
) -> np.ndarray:
    """(3S, 3S) the calibration's share of the centres of the spheres whose kept rim points
    (by role) are ``rims``."""
    thin = [{r: p[:: _stride(len(p))] for r, p in by_role.items()} for by_role in rims]
    steps = np.sqrt(np.clip(np.diag(covariance), 0, None))
    J = np.zeros((3 * len(rims), len(names)))
    for j in np.flatnonzero(steps > 0):
        d = np.zeros(len(names))
        d[j] = steps[j]
        hi = refit_centres(thin, _perturbed(cameras, names, d))
        lo = refit_centres(thin, _perturbed(cameras, names, -d))
        J[:, j] = (hi - lo).ravel() / (2 * steps[j])
    return J @ covariance @ J.T
