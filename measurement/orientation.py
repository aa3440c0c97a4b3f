"""Edge orientation: image gradients and smoothed edge normals along a pixel contour.

The gradient kernel is paper 001's 5 x 5 Kroon kernel (its Eq. 4 with the signs the extraction
lost), whose coefficients were optimised for angle accuracy; a 3 x 3 Sobel kernel is the
baseline. Both are scaled to unit gain on a ramp, so either gives grey levels per pixel.

Frames: images are (H, W) indexed [row, column]; points and vectors are (x, y) = (column, row)
pixels, OpenCV's convention.
"""

from typing import Literal

import cv2
import numpy as np
from scipy.signal import butter, filtfilt

from measurement.errors import InvalidInput

# Paper 001, Eq. 4: H differentiates along the row index (y). Correlating it with the ramp
# I = y gives -1.2026, so the y-derivative kernel for correlation (cv2.filter2D) is -H / 1.2026.
_KROON_H = np.array(
    [
        [0.0007, 0.0052, 0.0370, 0.0052, 0.0007],
        [0.0037, 0.1187, 0.2589, 0.1187, 0.0037],
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [-0.0037, -0.1187, -0.2589, -0.1187, -0.0037],
        [-0.0007, -0.0052, -0.0370, -0.0052, -0.0007],
    ]
)
_SOBEL_Y = np.array([[-1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]])


def _unit_ramp_gain(kernel_y: np.ndarray) -> np.ndarray:
    """``kernel_y`` scaled so that correlating it with the ramp I = y gives exactly 1."""
    rows = np.arange(kernel_y.shape[0]) - kernel_y.shape[0] // 2
    return kernel_y / float((kernel_y.sum(axis=1) * rows).sum())


# y-derivative correlation kernels; the x-derivative kernel of each is its transpose.
KERNELS_Y = {"kroon": _unit_ramp_gain(_KROON_H), "sobel": _unit_ramp_gain(_SOBEL_Y)}
Method = Literal["kroon", "sobel"]

MIN_CONTOUR_POINTS = 5
# Default low-pass cutoff of the normal angle along a contour: the wavelength, in pixels of arc
# length, that the zero-phase filter passes at half gain.
DEFAULT_CUTOFF_PX = 20.0
_FILTER_ORDER = 2
# Open contours: the line whose end value pivots the padding spans one cutoff wavelength
# (on straight and curved test edges longer lines gain little; shorter ones let noise in)
_END_FIT = 1.0


def _gradient_image(grey: np.ndarray, kernel_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gx, gy) images (H, W) from a y-derivative correlation kernel and its transpose."""
    img = np.asarray(grey, dtype=np.float64)
    if img.ndim != 2:
        raise InvalidInput(f"expected a 2-D grey image, got shape {img.shape}")
    gx = cv2.filter2D(img, cv2.CV_64F, kernel_y.T, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.filter2D(img, cv2.CV_64F, kernel_y, borderType=cv2.BORDER_REPLICATE)
    return gx, gy


def gradient_kroon(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kroon 5 x 5 gradient (gx, gy) of a grey image (H, W): two (H, W) float64 images in
    grey levels per pixel along x (columns) and y (rows); borders replicated."""
    return _gradient_image(grey, KERNELS_Y["kroon"])


def gradient_sobel(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sobel 3 x 3 gradient (gx, gy), scaled like :func:`gradient_kroon`."""
    return _gradient_image(grey, KERNELS_Y["sobel"])


def gradient_at(
    grey: np.ndarray, pixels: np.ndarray, method: Method = "kroon"
) -> tuple[np.ndarray, np.ndarray]:
    """The gradient (gx, gy), each (N,), at pixels (N, 2) (x, y), rounded to integers.

    Equal to indexing :func:`gradient_kroon` (or the Sobel one) at those pixels, without
    filtering the whole image: a contour touches a small fraction of a large frame.
    """
    kernel_y = KERNELS_Y[method]
    img = np.asarray(grey)
    h, w = img.shape
    px = np.rint(np.asarray(pixels)).astype(np.intp)
    k = np.arange(kernel_y.shape[0]) - kernel_y.shape[0] // 2
    # clipping the window to the image is cv2's BORDER_REPLICATE
    rows = np.clip(px[:, 1, None] + k, 0, h - 1)
    cols = np.clip(px[:, 0, None] + k, 0, w - 1)
    patch = img[rows[:, :, None], cols[:, None, :]].astype(np.float64)  # (N, k, k) [row, col]
    gy = np.einsum("nij,ij->n", patch, kernel_y)
    gx = np.einsum("nij,ij->n", patch, kernel_y.T)
    return gx, gy


def _contour_pixels(grey: np.ndarray, contour_px: np.ndarray) -> np.ndarray:
    """Validated integer contour pixels (N, 2) (x, y); accepts OpenCV's (N, 1, 2) too."""
    img = np.asarray(grey)
    if img.ndim != 2:
        raise InvalidInput(f"expected a 2-D grey image, got shape {img.shape}")
    pts = np.asarray(contour_px)
    if pts.ndim == 3 and pts.shape[1] == 1:
        pts = pts[:, 0, :]
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InvalidInput(f"contour must be (N, 2) pixels, got shape {pts.shape}")
    if len(pts) < MIN_CONTOUR_POINTS:
        raise InvalidInput(
            f"a contour needs at least {MIN_CONTOUR_POINTS} points for normals, got {len(pts)}"
        )
    px = np.rint(pts).astype(np.intp)
    h, w = img.shape
    if px.min() < 0 or px[:, 0].max() >= w or px[:, 1].max() >= h:
        raise InvalidInput("contour pixels lie outside the image")
    return px


def _arc_length(px: np.ndarray, closed: bool) -> tuple[np.ndarray, float]:
    """Arc length (N,) px at each contour pixel (N, 2) from the first, and the total length
    (with the closing step of a closed contour)."""
    steps = np.hypot(*np.diff(px, axis=0, append=px[:1]).T)
    s = np.concatenate([[0.0], np.cumsum(steps[:-1])])
    return s, float(s[-1] + steps[-1]) if closed else float(s[-1])


def _periodic_extension(
    theta: np.ndarray, s: np.ndarray, length: float, pad: int
) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped angles (N,) of a closed contour and their arc lengths (N,), extended by
    ``pad`` samples at both ends.

    One trip round a closed contour turns the angle by a whole number of turns (the winding),
    so sample i + N continues sample i plus that turn, one contour length further on.
    """
    n = theta.size
    closing = np.angle(np.exp(1j * (theta[0] - theta[-1])))  # the step from last to first
    turn = 2 * np.pi * np.round((theta[-1] - theta[0] + closing) / (2 * np.pi))
    q, r = np.divmod(np.arange(-pad, n + pad), n)
    return theta[r] + turn * q, s[r] + length * q


def _point_reflection(x: np.ndarray, pad: int, fit: int) -> tuple[np.ndarray, int]:
    """x (K,) extended at each end by up to ``pad`` samples reflected through the value there
    of a line fitted to the end's first ``fit`` samples; returns it and the pad used.

    Like scipy's odd padding this continues a trend (an arc's angle ramp) without a kink, but
    its pivot is not the end sample itself, whose noise would weigh twice there.
    """
    pad = min(pad, x.size - 1)
    k = np.arange(min(fit, x.size))
    head = np.polyval(np.polyfit(k, x[: k.size], 1), 0.0)
    tail = np.polyval(np.polyfit(k, x[::-1][: k.size], 1), 0.0)
    return np.concatenate([2 * head - x[pad:0:-1], x, 2 * tail - x[-2 : -pad - 2 : -1]]), pad


def smooth_angles(
    theta: np.ndarray, contour_px: np.ndarray, closed: bool, cutoff_px: float = DEFAULT_CUTOFF_PX
) -> np.ndarray:
    """Zero-phase low-pass of angles (N,) rad along a contour of pixels (N, 2) (x, y).

    The angles are resampled at 1 px of arc length (8-connected steps are 1 or sqrt 2 px, and
    filtering per sample would bend a circle's angle ramp by that jitter), filtered forwards
    and backwards by a Butterworth low-pass, and read back at the pixels. cutoff_px: the
    wavelength passed at half gain. Closed contours are padded with their own other end (so
    the start is not special), open ones by point reflection through a line fitted at each end.
    Returns unwrapped angles (N,) rad.
    """
    if not cutoff_px > 2.0:
        raise InvalidInput(f"cutoff_px must exceed 2 px (the Nyquist limit), got {cutoff_px}")
    theta = np.unwrap(theta)
    s, length = _arc_length(contour_px, closed)
    if length < 1.0:
        raise InvalidInput("the contour has no length: its pixels coincide")
    # the filter's response has decayed to ~1e-3 within a few cutoff wavelengths
    pad = int(np.ceil(3.0 * cutoff_px))
    if closed:
        theta_x, s_x = _periodic_extension(theta, s, length, pad)
    else:
        theta_x, s_x = theta, s
    grid = np.linspace(s_x[0], s_x[-1], max(int(np.ceil(s_x[-1] - s_x[0])) + 1, 2))
    spacing = grid[1] - grid[0]
    # filtfilt applies the filter twice: the -3 dB point of one pass is the half-gain point
    b, a = butter(_FILTER_ORDER, 2.0 * spacing / cutoff_px)
    resampled = np.interp(grid, s_x, theta_x)
    if closed:
        return np.interp(s, grid, filtfilt(b, a, resampled, padtype=None))
    extended, used = _point_reflection(resampled, pad, max(2, int(_END_FIT * cutoff_px / spacing)))
    smooth = filtfilt(b, a, extended, padtype=None)[used : used + grid.size]
    return np.interp(s, grid, smooth)


def contour_angles(
    grey: np.ndarray, contour_px: np.ndarray, method: Method = "kroon"
) -> np.ndarray:
    """Raw gradient direction (N,) rad, atan2(gy, gx), at each contour pixel (N, 2) (x, y)."""
    gx, gy = gradient_at(grey, _contour_pixels(grey, contour_px), method)
    return np.arctan2(gy, gx)


def contour_normals(
    grey: np.ndarray,
    contour_px: np.ndarray,
    closed: bool = True,
    cutoff_px: float = DEFAULT_CUTOFF_PX,
    method: Method = "kroon",
) -> np.ndarray:
    """Unit edge normals (N, 2) (x, y), pointing from dark to bright, along a pixel contour.

    contour_px: integer pixels (N, 2) (x, y), or OpenCV's (N, 1, 2), in order along the
    contour with 8-connected steps (cv2.findContours with CHAIN_APPROX_NONE). The gradient
    angle at each pixel is unwrapped and low-passed along the contour (:func:`smooth_angles`).
    """
    px = _contour_pixels(grey, contour_px)
    theta = smooth_angles(contour_angles(grey, px, method), px, closed, cutoff_px)
    return np.column_stack([np.cos(theta), np.sin(theta)])
