"""Subpixel edge location from intensity profiles: a logistic edge model fitted by LM.

The model of one profile sampled at offsets s (pixels along the edge normal) is

    f(s) = a + b / (1 + exp(-(s - s0) / w))

(the paper-001 form ``(p2 - p1) / (1 + 10^((p3 - s) p4)) + p1`` with natural units). The fit
is vectorised: thousands of profiles share one Levenberg-Marquardt loop with a damping factor
per profile.
"""

from dataclasses import dataclass

import numpy as np

from measurement.errors import DegenerateFit, InvalidInput

# Blur sigma of a Gaussian-blurred step whose least-squares logistic fit has scale w: 1.68 w
# (fitted to erf profiles of 17 samples, sigma 0.7-2 px: 1.65-1.68; slope matching gives 1.60).
LOGISTIC_TO_GAUSS_SIGMA = 1.68


@dataclass(frozen=True)
class EdgeFits:
    """Per-profile results, each array (M,).

    position: edge location s0 in pixels along the profile, relative to offset 0.
    position_std: its standard deviation from the fit's residuals and Jacobian.
    width: logistic scale w in pixels (``width * LOGISTIC_TO_GAUSS_SIGMA`` ~ blur sigma).
    contrast: b, signed grey-level step across the edge.
    residual_rms: RMS of the fit residuals, grey levels.
    converged: False where the fit did not settle or left the profile.
    """

    position: np.ndarray
    position_std: np.ndarray
    width: np.ndarray
    contrast: np.ndarray
    residual_rms: np.ndarray
    converged: np.ndarray


def sample_bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a 2-D image at float pixel coordinates (any matching shapes).

    Pure float64 arithmetic: cv2.remap quantises positions to 1/32 px, too coarse here.
    Coordinates outside the image are clamped to the border.
    """
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), w - 2)
    y0 = np.minimum(np.floor(y).astype(np.intp), h - 2)
    fx = x - x0
    fy = y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def sample_profiles(
    image: np.ndarray, origins: np.ndarray, directions: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """Intensity profiles (M, S): ``image`` at ``origins[m] + offsets[s] * directions[m]``.

    origins: (M, 2) pixels (x, y); directions: (M, 2) unit vectors; offsets: (S,) pixels.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    s = np.asarray(offsets, dtype=np.float64)
    xs = o[:, 0:1] + d[:, 0:1] * s[None, :]
    ys = o[:, 1:2] + d[:, 1:2] * s[None, :]
    return sample_bilinear(image, xs, ys)


def _logistic(s: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Model values (M, S) and Jacobian (M, S, 4) for parameters p = (a, b, s0, w), (M, 4)."""
    a, b, s0, w = (p[:, i : i + 1] for i in range(4))
    z = np.clip((s[None, :] - s0) / w, -50.0, 50.0)
    g = 1.0 / (1.0 + np.exp(-z))
    dg = g * (1.0 - g)
    J = np.empty((*g.shape, 4))
    J[..., 0] = 1.0
    J[..., 1] = g
    J[..., 2] = -b * dg / w
    J[..., 3] = -b * dg * z / w
    return a + b * g, J


def fit_edge_profiles(
    profiles: np.ndarray, offsets: np.ndarray, max_iter: int = 40, tol: float = 1e-7
) -> EdgeFits:
    """Fit the logistic edge model to each row of ``profiles`` (M, S) sampled at ``offsets`` (S,).

    Starts from the profile's end levels and its steepest gradient; stops a profile when its
    edge position moves less than ``tol`` pixels.
    """
    y = np.asarray(profiles, dtype=np.float64)
    s = np.asarray(offsets, dtype=np.float64)
    if y.ndim != 2 or y.shape[1] != s.size or s.size < 6:
        raise InvalidInput("profiles must be (M, S) with S >= 6 samples matching the offsets")
    m, n = y.shape
    k = max(2, n // 6)
    a0 = y[:, :k].mean(axis=1)
    b0 = y[:, -k:].mean(axis=1) - a0
    grad = np.abs(np.diff(y, axis=1))
    i = np.argmax(grad, axis=1)
    s0 = 0.5 * (s[i] + s[i + 1])
    p = np.column_stack([a0, b0, s0, np.full(m, 0.7)])
    lam = np.full(m, 1e-3)
    f, J = _logistic(s, p)
    cost = ((f - y) ** 2).sum(axis=1)
    active = np.ones(m, dtype=bool)
    settled = np.zeros(m, dtype=bool)
    eye = np.eye(4)
    for _ in range(max_iter):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        Ja, ra = J[idx], (f - y)[idx]
        JTJ = np.einsum("msi,msj->mij", Ja, Ja)
        JTr = np.einsum("msi,ms->mi", Ja, ra)
        damp = lam[idx, None, None] * (JTJ * eye)
        try:
            step = -np.linalg.solve(JTJ + damp + 1e-12 * eye, JTr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.zeros_like(JTr)
        trial = p[idx] + step
        trial[:, 3] = np.maximum(trial[:, 3], 0.05)
        f_t, J_t = _logistic(s, trial)
        cost_t = ((f_t - y[idx]) ** 2).sum(axis=1)
        better = cost_t < cost[idx]
        good = idx[better]
        p[good], f[good], J[good], cost[good] = (
            trial[better],
            f_t[better],
            J_t[better],
            cost_t[better],
        )
        lam[good] *= 0.3
        lam[idx[~better]] *= 10.0
        # A step this small ends the profile whether or not it lowered the cost: at the
        # optimum, rounding makes 'better' a coin toss.
        small = np.abs(step[:, 2]) < tol
        settled[idx[small]] = True
        active[idx[small | (lam[idx] > 1e8)]] = False

    dof = max(n - 4, 1)
    sigma2 = cost / dof
    JTJ = np.einsum("msi,msj->mij", J, J)
    cov_ss = np.full(m, np.inf)
    ok = np.abs(np.linalg.det(JTJ)) > 1e-300
    if ok.any():
        cov_ss[ok] = np.linalg.inv(JTJ[ok])[:, 2, 2]
    converged = settled & (p[:, 2] > s[0]) & (p[:, 2] < s[-1]) & (p[:, 3] < 0.25 * (s[-1] - s[0]))
    return EdgeFits(
        position=p[:, 2],
        position_std=np.sqrt(np.maximum(sigma2 * cov_ss, 0.0)),
        width=p[:, 3],
        contrast=p[:, 1],
        residual_rms=np.sqrt(cost / n),
        converged=converged,
    )


@dataclass(frozen=True)
class CoarseEllipse:
    """Pixel ellipse: centre (2,), semi-axes (a, b), rotation phi (rad)."""

    centre: np.ndarray
    a: float
    b: float
    phi: float

    def radius_at(self, theta: np.ndarray) -> np.ndarray:
        t = theta - self.phi
        return self.a * self.b / np.hypot(self.b * np.cos(t), self.a * np.sin(t))


def locate_rim(
    grey: np.ndarray, coarse: CoarseEllipse, half_length: int
) -> tuple[np.ndarray, np.ndarray]:
    """Subpixel rim points (N, 2) pixels and a validity mask (N,) from radial profiles.

    About one ray per pixel of circumference keeps profiles nearly independent. Each point is
    moved outwards by sigma^2 / (2 r): a blurred disk's half-level contour lies that far inside
    its true edge.
    """
    r_min = min(coarse.a, coarse.b)
    L = int(min(half_length, np.floor(0.5 * r_min)))
    if L < 3:
        raise DegenerateFit(f"feature of radius {r_min:.1f} px is too small for edge profiles")
    n_rays = int(np.clip(2 * np.pi * np.sqrt(coarse.a * coarse.b), 32, 20000))
    theta = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    dirs = np.column_stack([np.cos(theta), np.sin(theta)])
    r0 = coarse.radius_at(theta)
    offsets = np.arange(-L, L + 1, dtype=np.float64)
    profiles = sample_profiles(grey, coarse.centre + dirs * r0[:, None], dirs, offsets)
    fits = fit_edge_profiles(profiles, offsets)
    contrast = np.median(fits.contrast[fits.converged]) if fits.converged.any() else 0.0
    valid = fits.converged & (fits.contrast * np.sign(contrast) > 0.5 * abs(contrast))
    r = r0 + fits.position
    sigma = fits.width * LOGISTIC_TO_GAUSS_SIGMA
    r_corrected = r + sigma**2 / (2 * r)
    return coarse.centre + dirs * r_corrected[:, None], valid
