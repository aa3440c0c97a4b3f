"""Paper 001's limit: where a non-telecentric lens sees a part's side wall.

A distance between lines that does not straddle the point below the camera is biased by the
wall, and so is a boss's circle that does not hold that point. A bore shows its far wall from
anywhere but its own axis: the edge there follows the wall's bottom rim, inside the top rim
by about h d / Z (h the part's height, d the bore's distance from the point below the
camera, Z the camera's height).
"""

from collections.abc import Mapping

import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose, plane_to_image
from measurement.gauging import Circle, Edge, Line
from measurement.planar.recipe import Measurement, PlanarGaugeParams


def bores(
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


def side_wall_warnings(
    params: PlanarGaugeParams, edges: Mapping[str, Edge], plane: PlanePose, bores: set[str]
) -> dict[str, str]:
    """A warning per measured feature whose edges may follow a side wall, saying what to do."""
    centre = plane.camera_centre
    foot, height = centre[:2], abs(centre[2])
    out = {}
    for m in params.measurements:
        why = _circle_warning(m, edges, foot, height, bores, params.part_height_mm)
        if why is None and m.kind == "distance":
            why = _straddle_warning(m, edges, foot)
        if why is not None:
            out[m.feature] = why
    return out


def _circle_warning(
    m: Measurement,
    edges: Mapping[str, Edge],
    foot: np.ndarray,
    height: float,
    bores: set[str],
    part_height_mm: float,
) -> str | None:
    why = None
    for name in m.regions:
        c = edges[name]
        if not isinstance(c, Circle):
            continue
        offset = float(np.linalg.norm(foot - c.centre))
        if name in bores and part_height_mm * offset / height > 1e-3:
            why = (
                f"a bore seen {offset:.0f} mm off its axis: its far wall shows, and the edge "
                f"there lies about {part_height_mm * offset / height:.3f} mm inside "
                "its top rim; measure bores on the camera's axis or with a telecentric lens"
            )
        elif name not in bores and offset > c.radius:
            why = (
                "the point below the camera lies outside the circle: the cylinder's side "
                "wall is seen there and the edge follows its bottom rim; move the part "
                "under the camera"
            )
    return why


def _straddle_warning(m: Measurement, edges: Mapping[str, Edge], foot: np.ndarray) -> str | None:
    lines = [e for e in (edges[r] for r in m.regions) if isinstance(e, Line)]
    if len(lines) != 2:
        return None
    sides = [np.sign((foot - ln.point) @ ln.normal) for ln in lines]
    centre_sides = [
        np.sign((lines[1 - i].point - ln.point) @ ln.normal) for i, ln in enumerate(lines)
    ]
    if all(s == c for s, c in zip(sides, centre_sides, strict=True)):
        return None
    return (
        "the point below the camera is not between the two edges: the part's side "
        "wall may be seen; move the part under the camera"
    )
