"""A disk printed on (or cut through) a plane, seen by a calibrated camera.

Image formation: each pixel integrates the scene over its area (supersampled near the rim,
exact inside and outside), then Gaussian blur (PSF), additive Gaussian noise and rounding to
8 or 16 bit. Pixel (x, y) covers [x - 0.5, x + 0.5] x [y - 0.5, y + 0.5]: the centre of the
top-left pixel is (0, 0), the convention of the whole measurement library.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from measurement.camera import CameraIntrinsics, PlanePose, image_to_plane, plane_to_image


@dataclass(frozen=True)
class PlaneDiskScene:
    """Truth of one render: the disk (centre_mm (2,), radius_mm) on the plane Z = 0."""

    camera: CameraIntrinsics
    plane: PlanePose
    centre_mm: tuple[float, float]
    radius_mm: float
    disk_level: float = 50.0
    background_level: float = 200.0
    blur_sigma_px: float = 1.0
    noise_sigma: float = 2.0
    bit_depth: int = 8
    supersample: int = 16


def _coverage(scene: PlaneDiskScene) -> np.ndarray:
    cam = scene.camera
    ys, xs = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
    px = np.column_stack([xs.ravel(), ys.ravel()])
    centre = np.asarray(scene.centre_mm, dtype=np.float64)
    d = np.hypot(*(image_to_plane(px, cam, scene.plane) - centre).T) - scene.radius_mm
    # Local plane scale (mm per px) from the rim's image, to bound the band that needs sampling.
    rim = centre + scene.radius_mm * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    rim_px = plane_to_image(rim, cam, scene.plane)
    mm_per_px = 2 * scene.radius_mm / max(np.ptp(rim_px[:, 0]), np.ptp(rim_px[:, 1]))
    cover = (d < 0).astype(np.float64)
    band = np.flatnonzero(np.abs(d) < 1.5 * mm_per_px)
    n = scene.supersample
    sub = (np.arange(n) + 0.5) / n - 0.5
    sx, sy = np.meshgrid(sub, sub)
    offsets = np.column_stack([sx.ravel(), sy.ravel()])
    for chunk in np.array_split(band, max(1, len(band) // 4000)):
        pts = (px[chunk, None, :] + offsets[None, :, :]).reshape(-1, 2)
        dd = np.hypot(*(image_to_plane(pts, cam, scene.plane) - centre).T) - scene.radius_mm
        cover[chunk] = (dd.reshape(len(chunk), -1) < 0).mean(axis=1)
    return cover.reshape(cam.height, cam.width)


def render_plane_disk(scene: PlaneDiskScene, rng: np.random.Generator) -> np.ndarray:
    """Render the scene: (H, W) uint8 or uint16 grey image."""
    cover = _coverage(scene)
    img = scene.background_level + (scene.disk_level - scene.background_level) * cover
    if scene.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), scene.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    img = img + rng.normal(0.0, scene.noise_sigma, img.shape)
    top = 255 if scene.bit_depth == 8 else 65535
    dtype = np.uint8 if scene.bit_depth == 8 else np.uint16
    return np.clip(np.round(img), 0, top).astype(dtype)


def demo_scene(
    centre_mm: tuple[float, float] = (1.5, -2.0), radius_mm: float = 8.0, noise_sigma: float = 2.0
) -> PlaneDiskScene:
    """A 640 x 480 camera 250 mm above a slightly tilted plane (about 0.23 mm per pixel)."""
    camera = CameraIntrinsics(
        camera_matrix=np.array([[1100.0, 0.0, 322.5], [0.0, 1100.0, 237.5], [0.0, 0.0, 1.0]]),
        dist_coeffs=np.array([-0.08, 0.02, 0.0005, -0.0003, 0.0]),
        width=640,
        height=480,
    )
    R, _ = cv2.Rodrigues(np.array([0.06, -0.04, 0.01]))
    plane = PlanePose(R_cam_plane=R, t_cam_plane=np.array([-2.0, 3.0, 250.0]))
    return PlaneDiskScene(camera, plane, centre_mm, radius_mm, noise_sigma=noise_sigma)
