"""From radiance to a recorded frame: vignetting, noise, quantisation, JPEG.

The lens's blur is not here: it acts on the scene before the pixels integrate it, so the
renderer applies it (``RigCamera.psf_sigma_px``); blurring the integrated pixels instead
would lock edges to the pixel grid's phase.

Radiance 0..1 maps linearly onto the grey range [black_level, white_level] in digital
numbers (DN). Two noise models: Gaussian (a fixed sigma in DN, the usual test setting) or a
sensor (photon shot noise at ``gain_e_per_dn`` electrons per DN plus read noise in electrons).
"""

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class SensorModel:
    bit_depth: int = 8
    black_level: float = 0.0
    white_level: float = 255.0
    vignetting: float = 0.0
    noise_sigma_dn: float = 0.0
    gain_e_per_dn: float | None = None
    read_noise_e: float = 0.0
    jpeg_quality: int | None = None

    def __post_init__(self) -> None:
        if self.bit_depth not in (8, 16):
            raise ValueError("bit_depth must be 8 or 16")
        if self.jpeg_quality is not None and self.bit_depth != 8:
            raise ValueError("JPEG output needs bit_depth 8")

    def expected_variance_dn(self, mean_dn: float) -> float:
        """Noise variance of a flat field at ``mean_dn``, quantisation included."""
        var = self.noise_sigma_dn**2
        if self.gain_e_per_dn is not None:
            electrons = max(mean_dn - self.black_level, 0.0) * self.gain_e_per_dn
            var += (electrons + self.read_noise_e**2) / self.gain_e_per_dn**2
        return var + 1.0 / 12.0


def vignetting_gain(width: int, height: int, corner_falloff: float) -> np.ndarray:
    """(H, W) gain, 1 at the centre and 1 - corner_falloff in the corners (radial r^2 law)."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    r2 = ((xs - (width - 1) / 2) ** 2 + (ys - (height - 1) / 2) ** 2) / (
        ((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2
    )
    return 1.0 - corner_falloff * r2


def expose(radiance: np.ndarray, sensor: SensorModel, rng: np.random.Generator) -> np.ndarray:
    """Radiance (H, W) or (H, W, 3) in 0..1 -> the frame the camera records (uint8/uint16;
    colour is BGR). Noise-free when both noise settings are zero."""
    img = np.asarray(radiance, dtype=np.float64)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if sensor.vignetting > 0:
        gain = vignetting_gain(img.shape[1], img.shape[0], sensor.vignetting)
        img = img * (gain if img.ndim == 2 else gain[:, :, None])
    dn = sensor.black_level + img * (sensor.white_level - sensor.black_level)
    if sensor.gain_e_per_dn is not None:
        electrons = np.clip(dn - sensor.black_level, 0, None) * sensor.gain_e_per_dn
        electrons = rng.poisson(electrons).astype(np.float64)
        electrons += rng.normal(0.0, sensor.read_noise_e, electrons.shape)
        dn = sensor.black_level + electrons / sensor.gain_e_per_dn
    if sensor.noise_sigma_dn > 0:
        dn = dn + rng.normal(0.0, sensor.noise_sigma_dn, dn.shape)
    top = 255 if sensor.bit_depth == 8 else 65535
    frame: npt.NDArray[np.unsignedinteger] = np.clip(np.round(dn), 0, top).astype(
        np.uint8 if sensor.bit_depth == 8 else np.uint16
    )
    if sensor.jpeg_quality is not None:
        ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, sensor.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return np.asarray(cv2.imdecode(data, cv2.IMREAD_UNCHANGED))
    return frame
