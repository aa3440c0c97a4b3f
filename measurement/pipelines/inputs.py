"""What several pipelines do with their inputs: group the images by group index and camera,
and take the posed cameras of a rig."""

from collections.abc import Sequence

import numpy as np

from measurement.camera import Calibration
from measurement.errors import InvalidInput
from measurement.geometry import PosedCamera
from measurement.pipelines.base import InputImage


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
