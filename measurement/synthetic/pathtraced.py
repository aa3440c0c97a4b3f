"""The synthetic cells rendered by a second renderer nobody here wrote: Mitsuba 3, a
physically based path tracer (https://mitsuba.readthedocs.io), for validation.

The same scene descriptions as the project's ray caster (measurement.synthetic.render) are
turned into Mitsuba scenes: the perforated plate as triangle meshes (top face, chamfers,
bores, exit burrs, side faces), targets as bitmap textures, metals as a blend of a
Lambertian and a rough conductor (GGX), point lights and a sky, a black floor. Mitsuba then
does all the light transport, light bounced between surfaces inside the holes included,
and its own pixel filter stands in for the lens's PSF (a Gaussian of the PSF's and the
pixel's combined width). Its perspective camera has no lens distortion: rigs rendered here
have distortion-free lenses (``undistorted``), and their calibrations say so.

Mitsuba is an optional dependency (``pip install -e ".[validation]"``). Its fast CPU variant
needs LLVM 17 or newer (Debian 12: ``apt-get install libllvm19``); without it, the
single-threaded scalar variant is used, about ten times slower.
"""

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial import Delaunay

from measurement.calibration.target import TargetSpec
from measurement.camera import CameraIntrinsics
from measurement.synthetic.cameras import RigCamera
from measurement.synthetic.plate import PerforatedPlate, bump_heights
from measurement.synthetic.render import Radiance
from measurement.synthetic.shading import Lighting, Metal

SEGMENTS = 1440  # per circle: the chord sags 1e-5 of the radius, 0.0006 px at 12 MP
VERSION = 2  # of the scenes drawn here: a part of every cached render's key
TILE_PX = 512  # rendered in tiles of this size, so a 12 MP frame fits in memory
_FLIP = np.diag([-1.0, -1.0, 1.0])  # Mitsuba's camera: +x left, +y up; ours: right, down


def load(variant: str | None = None) -> Any:
    """The mitsuba module with a variant set: ``variant`` or the fastest that runs here."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        found = sorted(
            glob.glob("/usr/lib/*/libLLVM.so.1[7-9]*") + glob.glob("/usr/lib/*/libLLVM.so.2*")
        )
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found[-1]
    import mitsuba as mi

    if variant is not None:
        mi.set_variant(variant)
        return mi
    try:
        mi.set_variant("llvm_ad_mono")
        float((mi.Float(1.0) + 1.0)[0])  # the backend compiles (or fails) on first use
    except Exception:  # no usable LLVM: the scalar variant needs none
        mi.set_variant("scalar_mono")
    return mi


def undistorted(camera: RigCamera) -> RigCamera:
    """The camera with a distortion-free lens and square pixels (fy = fx), as Mitsuba's
    perspective camera is."""
    K = camera.intrinsics.camera_matrix.copy()
    K[1, 1] = K[0, 0]
    K[0, 1] = 0.0
    intr = CameraIntrinsics(K, np.zeros(5), camera.intrinsics.width, camera.intrinsics.height)
    return replace(camera, intrinsics=intr)


def sensor(mi: Any, camera: RigCamera, spp: int, crop: tuple[int, int, int, int]) -> dict:
    """The Mitsuba perspective sensor of a distortion-free camera, its film cropped to
    (x, y, w, h). Pixel centres are at integer coordinates as in the library (Mitsuba's
    film puts them at half-integers: its principal point offset is measured from the film's
    centre, with the opposite sign)."""
    intr = camera.intrinsics
    if np.any(intr.dist_coeffs) or abs(intr.camera_matrix[1, 1] - intr.camera_matrix[0, 0]) > 1e-9:
        raise ValueError("Mitsuba's camera has no lens distortion: use undistorted(camera)")
    K, W, H = intr.camera_matrix, intr.width, intr.height
    M = np.eye(4)
    M[:3, :3] = camera.R_world_cam @ _FLIP
    M[:3, 3] = camera.t_world_cam
    # the PSF (Gaussian) and the pixel (box) together: a Gaussian of their summed variance
    sigma = float(np.sqrt(camera.psf_sigma_px**2 + 1.0 / 12.0))
    x, y, w, h = crop
    return {
        "type": "perspective",
        "fov_axis": "x",
        "fov": float(np.degrees(2 * np.arctan(W / (2 * K[0, 0])))),
        "principal_point_offset_x": -float((K[0, 2] - (W / 2 - 0.5)) / W),
        "principal_point_offset_y": -float((K[1, 2] - (H / 2 - 0.5)) / H),
        "near_clip": 1.0,
        "far_clip": 1e6,
        "to_world": mi.ScalarTransform4f(M.tolist()),
        "film": {
            "type": "hdrfilm",
            "width": W,
            "height": H,
            "crop_offset_x": x,
            "crop_offset_y": y,
            "crop_width": w,
            "crop_height": h,
            "rfilter": {"type": "gaussian", "stddev": sigma},
            "pixel_format": "luminance",
        },
        "sampler": {"type": "multijitter", "sample_count": spp},
    }


def metal(material: Metal) -> dict:
    """A Lambertian part and a GGX rough conductor, each at full strength (a blend of weight
    1/2 with doubled reflectances: their sum, as the ray caster's BRDF is). The conductor's
    Fresnel is Mitsuba's own, exact for an index whose reflectance at normal incidence is
    ``f0`` (k = 0): it rises towards 1 at grazing angles, where bores are seen."""
    eta = (1 + np.sqrt(material.f0)) / (1 - np.sqrt(material.f0))
    return {
        "type": "twosided",
        "bsdf": {
            "type": "blendbsdf",
            "weight": 0.5,
            "bsdf_0": {
                "type": "diffuse",
                "reflectance": {"type": "rgb", "value": 2 * material.diffuse},
            },
            "bsdf_1": {
                "type": "roughconductor",
                "distribution": "ggx",
                "alpha": material.roughness,
                "eta": float(eta),
                "k": 0.0,
                "specular_reflectance": {"type": "rgb", "value": 2.0},
            },
        },
    }


def lights(mi: Any, lighting: Lighting) -> dict:
    """Point lights (Mitsuba's intensity: our irradiance at 100 mm times 100^2) and the sky
    (a constant environment, cut off below by the floor)."""
    out: dict = {"sky": {"type": "constant", "radiance": {"type": "rgb", "value": lighting.sky}}}
    for k, light in enumerate(lighting.lights):
        out[f"light{k}"] = {
            "type": "point",
            "position": list(light.position),
            "intensity": {"type": "rgb", "value": light.intensity * 100.0**2},
        }
    return out


def floor(mi: Any, z: float, albedo: float = 0.05, half: float = 5000.0) -> dict:
    """A dark diffuse floor at height z, square to Z: what the holes show."""
    to_world = mi.ScalarTransform4f().translate([0.0, 0.0, z]).scale([half, half, 1.0])
    return {
        "type": "rectangle",
        "to_world": to_world,
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}},
    }


def _mesh(mi: Any, name: str, vertices: np.ndarray, faces: np.ndarray, bsdf: dict) -> Any:
    mesh = mi.Mesh(name, len(vertices), len(faces), has_vertex_normals=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(vertices.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
    params.update()
    mesh.set_bsdf(mi.load_dict(bsdf))
    return mesh


def _ring(
    centre: np.ndarray,
    r_outer: np.ndarray,
    z_outer: float | np.ndarray,
    r_inner: np.ndarray,
    z_inner: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """A band of quads between two closed curves about a hole's axis (radii per segment,
    SEGMENTS of them): vertices (2 S, 3) and faces (2 S, 3), in plate coordinates."""
    a = np.linspace(0, 2 * np.pi, SEGMENTS, endpoint=False)
    d = np.column_stack([np.cos(a), np.sin(a)])
    outer = np.column_stack(
        [
            centre + d * np.asarray(r_outer)[..., None] * np.ones((SEGMENTS, 1)),
            np.broadcast_to(z_outer, SEGMENTS),
        ]
    )
    inner = np.column_stack(
        [
            centre + d * np.asarray(r_inner)[..., None] * np.ones((SEGMENTS, 1)),
            np.broadcast_to(z_inner, SEGMENTS),
        ]
    )
    i = np.arange(SEGMENTS)
    j = (i + 1) % SEGMENTS
    faces = np.vstack(
        [np.column_stack([i, j, SEGMENTS + i]), np.column_stack([j, SEGMENTS + j, SEGMENTS + i])]
    )
    return np.vstack([outer, inner]), faces


def plate_shapes(mi: Any, plate: PerforatedPlate, texel_mm: float = 0.1) -> dict:
    """The plate as meshes in world coordinates: the top face (holes cut at the top rims,
    nicks included) textured by its albedo, each hole's chamfer (or nick slope), bore and
    exit burrs, and the side faces."""
    c, T = plate.chamfer_mm, plate.thickness
    x0, x1, y0, y1 = plate.extent
    a = np.linspace(0, 2 * np.pi, SEGMENTS, endpoint=False)
    shapes: dict = {}
    top_points, rim = [], []
    for k, (centre, r) in enumerate(zip(plate.centres, plate.radii, strict=True)):
        nick = bump_heights(plate.nicks, np.full(SEGMENTS, k), a)
        top_r = r + c + nick
        rim.append(top_r)
        top_points.append(centre + np.column_stack([np.cos(a), np.sin(a)]) * top_r[:, None])
    # the top face: Delaunay over the rims and a grid kept clear of them, holes dropped
    step = 2.0
    gx, gy = np.meshgrid(np.arange(x0, x1 + step / 2, step), np.arange(y0, y1 + step / 2, step))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    near = np.min(
        np.linalg.norm(grid[:, None] - plate.centres[None], axis=2) - (plate.radii + c)[None] - 1.0,
        axis=1,
    )
    boundary = [np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])]
    points = np.vstack([grid[near > 0], *boundary, *top_points])
    tri = Delaunay(points)
    mid = points[tri.simplices].mean(axis=1)
    inside = np.zeros(len(mid), dtype=bool)
    for k, centre in enumerate(plate.centres):
        d = mid - centre
        at = np.interp(np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi), a, rim[k], period=2 * np.pi)
        inside |= np.hypot(d[:, 0], d[:, 1]) < at  # the rim at each triangle's angle, nicks too
    faces = tri.simplices[~inside]
    top_world = _to_world(plate, np.column_stack([points, np.zeros(len(points))]))
    shapes["top"] = _top_mesh(mi, plate, top_world, points, faces, texel_mm)
    for k, (centre, r) in enumerate(zip(plate.centres, plate.radii, strict=True)):
        slope = rim[k] - r  # the chamfer (and nicks) at 45 degrees down to the bore
        if np.any(slope > 0):
            v, f = _ring(centre, rim[k], 0.0, np.full(SEGMENTS, r), -slope)
            shapes[f"chamfer{k}"] = _mesh(
                mi, f"chamfer{k}", _to_world(plate, v), f, metal(plate.bore)
            )
        if T > 0:
            v, f = _ring(
                centre, np.full(SEGMENTS, r), -np.maximum(slope, 0), np.full(SEGMENTS, r), -T
            )
            shapes[f"bore{k}"] = _mesh(mi, f"bore{k}", _to_world(plate, v), f, metal(plate.bore))
            burr = bump_heights(plate.burrs, np.full(SEGMENTS, k), a)
            if np.any(burr > 0):
                v, f = _ring(centre, np.full(SEGMENTS, r), -T, r - burr, -T)
                shapes[f"burr{k}"] = _mesh(
                    mi, f"burr{k}", _to_world(plate, v), f, metal(plate.bore)
                )
    if T > 0:
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        v = np.vstack(
            [np.column_stack([corners, np.zeros(4)]), np.column_stack([corners, np.full(4, -T)])]
        )
        i = np.arange(4)
        j = (i + 1) % 4
        f = np.vstack([np.column_stack([i, j, 4 + i]), np.column_stack([j, 4 + j, 4 + i])])
        shapes["sides"] = _mesh(mi, "sides", _to_world(plate, v), f, metal(plate.bore))
    return shapes


def _to_world(plate: PerforatedPlate, points: np.ndarray) -> np.ndarray:
    return points @ plate.R_world_obj.T + plate.t_world_obj


def _top_mesh(
    mi: Any,
    plate: PerforatedPlate,
    world: np.ndarray,
    xy: np.ndarray,
    faces: np.ndarray,
    texel_mm: float,
) -> Any:
    """The top face with the plate's albedo (texture and stains) as a bitmap over it."""
    x0, x1, y0, y1 = plate.extent
    bsdf = metal(plate.top)
    if plate.albedo is not None:
        nx, ny = int(np.ceil((x1 - x0) / texel_mm)), int(np.ceil((y1 - y0) / texel_mm))
        u = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        v = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
        mu, mv = np.meshgrid(u, v)
        factor = plate.albedo(np.column_stack([mu.ravel(), mv.ravel()]))[:, 0].reshape(ny, nx)

        def texture(scale: float) -> dict:
            image = np.ascontiguousarray((scale * factor)[::-1], dtype=np.float32)
            return {"type": "bitmap", "bitmap": mi.Bitmap(image), "raw": True}

        bsdf["bsdf"]["bsdf_0"]["reflectance"] = texture(2 * plate.top.diffuse)
        bsdf["bsdf"]["bsdf_1"]["specular_reflectance"] = texture(2.0)
    mesh = mi.Mesh(
        "top", len(world), len(faces), has_vertex_normals=False, has_vertex_texcoords=True
    )
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(world.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
    uv = np.column_stack([(xy[:, 0] - x0) / (x1 - x0), (xy[:, 1] - y0) / (y1 - y0)])
    params["vertex_texcoords"] = mi.Float(uv.astype(np.float32).ravel())
    params.update()
    mesh.set_bsdf(mi.load_dict(bsdf))
    return mesh


def render(
    mi: Any,
    shapes: dict,
    camera: RigCamera,
    spp: int = 64,
    max_depth: int = 4,
    seed: int = 0,
) -> Radiance:
    """The radiance (H, W, 1) a distortion-free camera records of the scene ``shapes``
    (Mitsuba shape, emitter and object dicts by name), path traced with ``spp`` samples per
    pixel and up to ``max_depth`` bounces, tile by tile. The depth map is not rendered
    (NaN)."""
    W, H = camera.intrinsics.width, camera.intrinsics.height
    out = np.zeros((H, W, 1))
    for y in range(0, H, TILE_PX):
        for x in range(0, W, TILE_PX):
            crop = (x, y, min(TILE_PX, W - x), min(TILE_PX, H - y))
            scene = mi.load_dict(
                {
                    "type": "scene",
                    "integrator": {"type": "path", "max_depth": max_depth},
                    "sensor": sensor(mi, camera, spp, crop),
                    **shapes,
                }
            )
            tile = np.array(mi.render(scene, spp=spp, seed=seed + y * W + x))
            out[y : y + crop[3], x : x + crop[2], 0] = tile.reshape(crop[3], crop[2], -1)[:, :, 0]
    return Radiance(out, np.full((H, W), np.nan))


@dataclass(frozen=True, eq=False)
class Board:
    """A printed target lying on its plane (frame of TargetSpec.object_points), as a bitmap
    with one texel per square (nearest: the squares' edges exact)."""

    target: TargetSpec
    R_world_board: np.ndarray
    t_world_board: np.ndarray


def _board_texture(board: Board) -> tuple[np.ndarray, np.ndarray]:
    """A chessboard's albedo bitmap (one texel per square, 0.1 dark, 0.9 light; rows from
    the top of the texture) and the to_world (4, 4) of the rectangle it covers: Mitsuba's
    rectangle spans [-1, 1]^2 with uv (0, 0) at (-1, -1)."""
    t = board.target
    if t.kind != "chessboard":
        raise ValueError("the second renderer draws chessboards only")
    x0, x1, y0, y1 = t.bounds()
    p = t.pitch_mm
    # one texel per square from -p .. cols * p (inner corners at multiples of p)
    nx, ny = round((x1 - x0) / p), round((y1 - y0) / p)
    ix = np.floor((x0 + (np.arange(nx) + 0.5) * p) / p)
    iy = np.floor((y0 + (np.arange(ny) + 0.5) * p) / p)
    gx, gy = np.meshgrid(ix, iy)
    inside = (gx >= -1) & (gx <= t.cols - 1) & (gy >= -1) & (gy <= t.rows - 1)
    albedo = np.where(inside & ((gx + gy) % 2 == 0), 0.1, 0.9).astype(np.float32)
    local = np.eye(4)
    local[:3, :3] = np.diag([(x1 - x0) / 2, (y1 - y0) / 2, 1.0])
    local[:3, 3] = [(x0 + x1) / 2, (y0 + y1) / 2, 0.0]
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = board.R_world_board, board.t_world_board
    return np.ascontiguousarray(albedo[::-1]), pose @ local


def board_shapes(
    mi: Any, boards: Sequence[Board], camera: RigCamera, background: float = 0.3
) -> dict:
    """Chessboards as textured rectangles under a uniform sky that lights them to their
    albedo (0.1 dark, 0.9 light), before a backdrop of radiance ``background`` far behind
    them as ``camera`` looks (it lights only their backs)."""
    out: dict = {"sky": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}}}
    for k, board in enumerate(boards):
        albedo, to_world = _board_texture(board)
        out[f"board{k}"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(to_world.tolist()),
            "bsdf": {
                "type": "twosided",
                "bsdf": {
                    "type": "diffuse",
                    "reflectance": {
                        "type": "bitmap",
                        "bitmap": mi.Bitmap(albedo),
                        "filter_type": "nearest",
                        "raw": True,
                    },
                },
            },
        }
    axis = camera.R_world_cam[:, 2]
    behind = np.eye(4)
    behind[:3, :3] = camera.R_world_cam @ np.diag([1e5, 1e5, -1.0])  # facing the camera
    behind[:3, 3] = camera.t_world_cam + 2e4 * axis
    out["backdrop"] = {
        "type": "rectangle",
        "to_world": mi.ScalarTransform4f(behind.tolist()),
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
        "emitter": {"type": "area", "radiance": {"type": "rgb", "value": background}},
    }
    return out


BACKLIGHT = 0.92  # the backlight's radiance (measurement.synthetic.cells.gauging.BACKLIGHT)
STEEL = Metal(diffuse=0.05, f0=0.6, roughness=0.08)  # a lapped gauge block: near a mirror


def backlit_cell(mi: Any, extent: tuple[float, float, float, float], ambient: float) -> dict:
    """Paper 001's cell: the backlight's surface (Z = 0, an emitter) and the room's dim
    light as a sky of radiance ``ambient``."""
    x0, x1, y0, y1 = extent
    to_world = (
        mi.ScalarTransform4f()
        .translate([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        .scale([(x1 - x0) / 2, (y1 - y0) / 2, 1.0])
    )
    return {
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": ambient}},
        "backlight": {
            "type": "rectangle",
            "to_world": to_world,
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": BACKLIGHT}},
        },
    }


def gauge_block(
    mi: Any, half_size: tuple[float, float, float], R: np.ndarray, centre: np.ndarray
) -> dict:
    """A steel block (box of ``half_size`` mm about ``centre``, turned by R)."""
    M = np.eye(4)
    M[:3, :3] = R @ np.diag(half_size)
    M[:3, 3] = centre
    return {"type": "cube", "to_world": mi.ScalarTransform4f(M.tolist()), "bsdf": metal(STEEL)}


def glass_slide(
    mi: Any, size: tuple[float, float, float], R: np.ndarray, centre: np.ndarray
) -> dict:
    """A glass slide (box, refractive index 1.5) that refracts the backlight below a part."""
    M = np.eye(4)
    M[:3, :3] = R @ np.diag(np.asarray(size) / 2)
    M[:3, 3] = centre
    return {
        "type": "cube",
        "to_world": mi.ScalarTransform4f(M.tolist()),
        "bsdf": {"type": "dielectric", "int_ior": 1.5},
    }


def steel_cylinder(mi: Any, radius: float, height: float, centre: tuple[float, float]) -> dict:
    """A steel cylinder standing on the backlight (its mantle and top cap)."""
    x, y = centre
    return {
        "mantle": {
            "type": "cylinder",
            "p0": [x, y, 0.0],
            "p1": [x, y, height],
            "radius": radius,
            "bsdf": metal(STEEL),
        },
        "cap": {
            "type": "disk",
            "to_world": mi.ScalarTransform4f()
            .translate([x, y, height])
            .scale([radius, radius, 1.0]),
            "bsdf": metal(STEEL),
        },
    }


def backlit_board(mi: Any, board: Board) -> dict:
    """A translucent chessboard lying on the backlight (paper 001's reference target): its
    light squares pass the backlight, its dark ones hold it back; an emitter with that
    pattern, drawn on the board's face."""
    albedo, to_world = _board_texture(board)
    return {
        "type": "rectangle",
        "flip_normals": True,  # the board's Z points down into the backlight: light goes up
        "to_world": mi.ScalarTransform4f(to_world.tolist()),
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
        "emitter": {
            "type": "area",
            "radiance": {
                "type": "bitmap",
                "bitmap": mi.Bitmap(albedo * BACKLIGHT),
                "filter_type": "nearest",
                "raw": True,
            },
        },
    }
