"""Small conversions of decoded frames shared by the pipelines."""

import cv2
import numpy as np

from measurement.errors import InvalidInput


def to_grey(pixels: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3|4) BGR(A), uint8/uint16 -> (H, W) float64 grey, same grey scale."""
    img = np.asarray(pixels)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3 and img.shape[2] == 3:
        img = (
            cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            if img.dtype == np.uint8
            else (img.astype(np.float64) @ np.array([0.114, 0.587, 0.299]))
        )
    if img.ndim != 2:
        raise InvalidInput(f"expected a grey or BGR image, got shape {img.shape}")
    return img.astype(np.float64)


def to_display_bgr(grey: np.ndarray) -> np.ndarray:
    """Float grey (H, W) of any range -> uint8 BGR (H, W, 3), stretched to the full range."""
    lo, hi = float(np.min(grey)), float(np.max(grey))
    scaled = (grey - lo) * (255.0 / max(hi - lo, 1e-9))
    return cv2.cvtColor(np.clip(scaled, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
