"""What several pipelines do with their inputs: group the images by group index and camera,
decode a group's images, time the groups, and take the posed cameras of a rig."""

from collections.abc import Mapping, Sequence
from itertools import pairwise

import numpy as np

from measurement.camera import Calibration, CameraIntrinsics
from measurement.errors import InvalidInput
from measurement.geometry import PosedCamera
from measurement.pipelines.base import InputImage, check_image_size


def posed_cameras(calibration: Calibration, roles: Sequence[str]) -> tuple[PosedCamera, ...]:
    """The cameras ``roles`` with their poses; the first must be the rig's reference."""
    cams = tuple((calibration.camera(r), *calibration.pose(r)) for r in roles)
    R, t = cams[0][1], cams[0][2]
    if not (np.allclose(R, np.eye(3)) and np.allclose(t, 0)):
        raise InvalidInput(
            f"camera '{roles[0]}' must be the rig's reference camera (the first in roles)"
        )
    return cams


def by_group(
    images: Sequence[InputImage], roles: Sequence[str], what: str = "station"
) -> dict[int, dict[str, InputImage]]:
    """The images by group index (none: group 0), then by camera: one image of each camera
    per group. ``what`` names a group in the messages (a station, a frame)."""
    groups: dict[int, dict[str, InputImage]] = {}
    for image in images:
        if image.role not in roles:
            raise InvalidInput(
                f"image '{image.name}' is from camera '{image.role}'; this recipe uses "
                f"{' and '.join(roles)}"
            )
        group = groups.setdefault(image.group or 0, {})
        if image.role in group:
            raise InvalidInput(
                f"{what} {image.group or 0} has two images of camera '{image.role}': give "
                f"each image its {what}"
            )
        group[image.role] = image
    return groups


def group_pixels(
    group: Mapping[str, InputImage], cameras: Mapping[str, CameraIntrinsics]
) -> dict[str, np.ndarray]:
    """The decoded image of every camera of ``cameras`` in one group, each checked against
    the size its camera was calibrated at."""
    missing = [r for r in cameras if r not in group]
    if missing:
        raise InvalidInput(f"no image from camera '{missing[0]}'")
    frames = {}
    for role, cam in cameras.items():
        pixels = group[role].pixels()
        check_image_size(group[role], pixels[..., 0] if pixels.ndim == 3 else pixels, cam)
        frames[role] = pixels
    return frames


def group_times(
    grouped: Mapping[int, Mapping[str, InputImage]], order: Sequence[int], what: str
) -> list[float] | None:
    """Each group's time, its images' earliest timestamp, where every image has one (they
    must rise with the group number); None where any has none."""
    stamps = [[i.timestamp_s for i in grouped[k].values()] for k in order]
    if not all(t is not None for group in stamps for t in group):
        return None
    times = [float(min(t for t in group if t is not None)) for group in stamps]
    if any(b <= a for a, b in pairwise(times)):
        raise InvalidInput(
            f"the {what}s' timestamps must increase with their {what} number (group): "
            + ", ".join(f"{what} {k} at {t:g} s" for k, t in zip(order, times, strict=True))
        )
    return times
