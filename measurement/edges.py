"""Subpixel edge location from intensity profiles: a logistic edge model fitted per profile.

The model of one profile sampled at offsets s (pixels along the edge normal) is

    f(s) = a + b / (1 + exp(-(s - s0) / w))

(the paper-001 form ``(p2 - p1) / (1 + 10^((p3 - s) p4)) + p1`` with natural units). The fit
is vectorised: thousands of profiles share one Gauss-Newton loop in which the levels a, b are
eliminated in closed form (variable projection), leaving a 2 x 2 system per profile.
"""

from dataclasses import dataclass

import numpy as np

from measurement.errors import DegenerateFit, InvalidInput

# Blur sigma of a Gaussian-blurred step whose least-squares logistic fit has scale w: 1.68 w
# (fitted to erf profiles of 17 samples, sigma 0.7-2 px: 1.65-1.68; slope matching gives 1.60).
LOGISTIC_TO_GAUSS_SIGMA = 1.68


@dataclass(frozen=True, eq=False)
class EdgeFits:
    """Per-profile results, each array (M,).

    position: edge location s0 in pixels along the profile, relative to offset 0.
    position_std: its standard deviation from the fit's residuals and Jacobian.
    width: logistic scale w in pixels (``width * LOGISTIC_TO_GAUSS_SIGMA`` ~ blur sigma).
    contrast: b, signed grey-level step across the edge (NaN where the model degenerated).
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
    """Bilinear samples (float64, the shape of x) of a 2-D image at float pixel coordinates.

    Pure float64 arithmetic: cv2.remap quantises positions to 1/32 px, too coarse here. Only
    the four neighbours of each sample are converted, never the whole (maybe 8-bit) image.
    Coordinates outside the image are clamped to the border.
    """
    img = np.asarray(image)
    if img.ndim != 2 or min(img.shape) < 2:
        raise InvalidInput(f"expected a 2-D image of at least 2 x 2 pixels, got {img.shape}")
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    # truncation is floor for these non-negative values
    x0 = np.minimum(x.astype(np.intp), w - 2)
    y0 = np.minimum(y.astype(np.intp), h - 2)
    fx = x - x0
    fy = y - y0
    flat = img.ravel()
    i = y0 * w + x0
    # each product with a float64 weight promotes an integer pixel before any subtraction
    top = flat[i] * (1 - fx) + flat[i + 1] * fx
    bottom = flat[i + w] * (1 - fx) + flat[i + w + 1] * fx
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


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise inner products (M,) of two (M, S) arrays."""
    return np.einsum("ms,ms->m", u, v)


@dataclass(frozen=True, eq=False)
class _Linearisation:
    """The logistic model at (s0, w) with a and b eliminated, each array (M,).

    a, b: the least-squares levels for this (s0, w); cost: sum of squared residuals;
    step_s0, step_w: the Gauss-Newton step of the reduced problem; var_s0: the (s0, s0)
    element of the inverse normal matrix of all four parameters (the variance per unit noise).
    """

    a: np.ndarray
    b: np.ndarray
    cost: np.ndarray
    step_s0: np.ndarray
    step_w: np.ndarray
    var_s0: np.ndarray


def _linearise(
    y: np.ndarray, y_sum: np.ndarray, s: np.ndarray, s0: np.ndarray, w: np.ndarray
) -> _Linearisation:
    """Variable projection (Kaufman's form) of the logistic fit of profiles y (M, S).

    The model a + b g is linear in (a, b) given g = 1 / (1 + exp(-(s - s0) / w)), so a and b
    are solved in closed form and only (s0, w) iterate: a 2 x 2 system per profile, written
    out from row sums instead of batched 4 x 4 solves.
    """
    n = s.size
    z = (s[None, :] - s0[:, None]) / w[:, None]
    with np.errstate(over="ignore"):
        g = 1.0 / (1.0 + np.exp(-z))
    # normal equations of the columns (1, g): [[n, sg], [sg, sgg]]
    sg, sgg = g.sum(axis=1), _dot(g, g)
    det = n * sgg - sg**2
    b = (n * _dot(g, y) - sg * y_sum) / det
    a = (y_sum - b * sg) / n
    r = y - a[:, None] - b[:, None] * g
    # df/ds0 = c u and df/dw = c v with c = -b / w
    u = g - g * g
    v = u * z
    su, sgu, sv, sgv = u.sum(axis=1), _dot(g, u), v.sum(axis=1), _dot(g, v)

    def in_span(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """p^T L (L^T L)^-1 L^T q for L = (1, g), from p's and q's sums (p0, p1), (q0, q1)."""
        return (p0 * (sgg * q0 - sg * q1) + p1 * (n * q1 - sg * q0)) / det

    # Gram matrix of (u, v) projected off span(1, g); r is already orthogonal to that span
    A = _dot(u, u) - in_span(su, sgu, su, sgu)
    B = _dot(u, v) - in_span(su, sgu, sv, sgv)
    C = _dot(v, v) - in_span(sv, sgv, sv, sgv)
    D = A * C - B**2
    c = -b / w
    ur, vr = _dot(u, r), _dot(v, r)
    return _Linearisation(
        a=a,
        b=b,
        cost=_dot(r, r),
        step_s0=(C * ur - B * vr) / (c * D),
        step_w=(A * vr - B * ur) / (c * D),
        var_s0=C / (c**2 * D),
    )


def _start(y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starting (s0, w), each (M,): the steepest step refined by a 3-point parabola, and the
    width whose logistic slope b / (4 w) matches that step."""
    m, n = y.shape
    k = max(2, n // 6)
    rise = y[:, -k:].mean(axis=1) - y[:, :k].mean(axis=1)
    d = np.diff(y, axis=1) * np.sign(rise)[:, None]
    rows = np.arange(m)
    j = np.clip(np.argmax(d, axis=1), 1, n - 3)
    dm, d0, dp = d[rows, j - 1], d[rows, j], d[rows, j + 1]
    curvature = dm - 2 * d0 + dp
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.clip(np.where(curvature < 0, 0.5 * (dm - dp) / curvature, 0.0), -0.5, 0.5)
        step = s[j + 1] - s[j]
        s0 = 0.5 * (s[j] + s[j + 1]) + vertex * step
        w = np.clip(np.abs(rise) * step / (4 * d0), 0.2, 0.25 * (s[-1] - s[0]))
    return s0, np.where(np.isfinite(w), w, 0.2)


def fit_edge_profiles(
    profiles: np.ndarray,
    offsets: np.ndarray,
    max_iter: int = 10,
    tol: float = 1e-4,
    start: tuple[np.ndarray, np.ndarray] | None = None,
) -> EdgeFits:
    """Fit the logistic edge model to each row of ``profiles`` (M, S) sampled at ``offsets`` (S,).

    Gauss-Newton on (s0, w) with the levels a, b eliminated (variable projection), all
    profiles in step; each step is limited to 1 px in s0 and a factor 2 in w. Stops when every
    profile's next step in s0 is below ``tol`` pixels: 4-6 iterations from the default start
    (the steepest step and its slope), fewer from a close ``start`` (s0 (M,), w (M,)) px.
    """
    y = np.asarray(profiles, dtype=np.float64)
    s = np.asarray(offsets, dtype=np.float64)
    if y.ndim != 2 or y.shape[1] != s.size or s.size < 6:
        raise InvalidInput("profiles must be (M, S) with S >= 6 samples matching the offsets")
    n = s.size
    y_sum = y.sum(axis=1)
    if start is None:
        s0, w = _start(y, s)
    else:
        s0, w = (np.broadcast_to(np.asarray(v, dtype=np.float64), y.shape[:1]) for v in start)
        if not np.all(np.isfinite(s0) & (w > 0)):
            raise InvalidInput("start must hold finite positions and positive widths")
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = _linearise(y, y_sum, s, s0, w)
        for _ in range(max_iter):
            # a failed linearisation (no edge: b = 0, or g saturated) leaves its profile
            # where it is, so its step stays non-finite: it ends unconverged, holding no one up
            if np.all((np.abs(lin.step_s0) < tol) | ~np.isfinite(lin.step_s0)):
                break
            s0 = s0 + np.clip(np.nan_to_num(lin.step_s0), -1.0, 1.0)
            w = np.clip(w + np.nan_to_num(lin.step_w), 0.5 * w, 2.0 * w)
            lin = _linearise(y, y_sum, s, s0, w)
        # var_s0 is not finite and positive where the model degenerated (no contrast)
        determined = np.isfinite(lin.var_s0) & (lin.var_s0 > 0)
        position_std = np.where(determined, np.sqrt(lin.cost / max(n - 4, 1) * lin.var_s0), np.inf)
    converged = (
        determined
        & (np.abs(lin.step_s0) < tol)
        & (s0 > s[0])
        & (s0 < s[-1])
        & (w < 0.25 * (s[-1] - s[0]))
    )
    return EdgeFits(
        position=s0,
        position_std=position_std,
        width=w,
        contrast=lin.b,
        residual_rms=np.sqrt(lin.cost / n),
        converged=converged,
    )


@dataclass(frozen=True, eq=False)
class CoarseEllipse:
    """Pixel ellipse: centre (2,), semi-axes (a, b), rotation phi (rad)."""

    centre: np.ndarray
    a: float
    b: float
    phi: float

    def radius_at(self, theta: np.ndarray) -> np.ndarray:
        t = theta - self.phi
        return self.a * self.b / np.hypot(self.b * np.cos(t), self.a * np.sin(t))


@dataclass(frozen=True, eq=False)
class EdgePoints:
    """Subpixel edge points refined along given normals, in image pixels (x, y).

    points: (N, 2) the edge's half-level point on each sampling line.
    offset: (N,) its signed distance from the starting point along the normal, px.
    position_std: (N,) standard deviation of offset (so of the point along the normal), px.
    width: (N,) logistic scale w, px (``width * LOGISTIC_TO_GAUSS_SIGMA`` ~ blur sigma).
    contrast: (N,) grey-level step along the normal direction (positive: dark to bright).
    valid: (N,) the fit converged inside the profile with a contrast of the edge's sign and
    at least half the median contrast of all the points (of its group, where grouped).
    """

    points: np.ndarray
    offset: np.ndarray
    position_std: np.ndarray
    width: np.ndarray
    contrast: np.ndarray
    valid: np.ndarray


def _valid(fits: EdgeFits, groups: np.ndarray | None) -> np.ndarray:
    """Converged fits whose contrast has the median's sign and at least half its size; the
    median of their group where ``groups`` (N,) labels the points."""
    ok = fits.converged
    if groups is None:
        typical: np.ndarray | float = np.median(fits.contrast[ok]) if ok.any() else 0.0
    else:
        typical = _group_medians(fits.contrast, ok, np.asarray(groups))
    return ok & (fits.contrast * np.sign(typical) > 0.5 * np.abs(typical))


def _group_medians(values: np.ndarray, use: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """(N,) the median of the used values (N,) of each point's group (0 where it has none),
    in one sort for all groups."""
    if groups.shape != values.shape:
        raise InvalidInput(f"groups must label each of the {len(values)} points")
    labels, inverse = np.unique(groups, return_inverse=True)
    lab, val = inverse[use], values[use]
    order = np.lexsort((val, lab))
    lab, val = lab[order], val[order]
    count = np.bincount(lab, minlength=len(labels))
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    has = count > 0
    lo = start + np.maximum(count - 1, 0) // 2
    hi = start + count // 2
    median = np.zeros(len(labels))
    median[has] = 0.5 * (val[lo[has]] + val[hi[has]])
    return median[inverse]


def refine_edge_points(
    grey: np.ndarray,
    points_px: np.ndarray,
    normals: np.ndarray,
    half_length: int = 8,
    recentre: bool = True,
    groups: np.ndarray | None = None,
) -> EdgePoints:
    """Subpixel edge points from profiles of ``grey`` (H, W) along unit normals (N, 2).

    Each profile has 2 * half_length + 1 bilinear samples 1 px apart along its normal; the
    logistic fit's s0 moves the point of points_px (N, 2) (x, y) along it.

    recentre: sample and fit a second time, centred on the points found. Bilinear
    interpolation smooths the image least at pixel centres, so a profile that starts on a
    pixel (a contour pixel, always on one side of the edge) sees an edge steepened more on
    one side than the other: about 0.008 px of bias at blur 1 px, which the centred sampling
    removes. Points that already lie on the edge at all phases of the pixel grid (rays from a
    coarse fit) need no second pass.

    position_std assumes independent samples; bilinear samples between pixel centres share
    pixels, which makes it about 15 % optimistic for edges at oblique angles.

    The validity test compares each contrast with the median of the call's points, or of
    their group where ``groups`` (N,) labels them: points of one edge (or of edges of like
    contrast) belong in one call or one group. On a curved edge the half-level point lies
    sigma^2 / (2 r) towards the centre of curvature (sigma: blur, r: radius).
    """
    pts = np.asarray(points_px, dtype=np.float64)
    dirs = np.asarray(normals, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or dirs.shape != pts.shape:
        raise InvalidInput(
            f"points and normals must both be (N, 2), got {pts.shape} and {dirs.shape}"
        )
    if len(pts) == 0:
        raise InvalidInput("no edge points to refine")
    if half_length < 3:
        raise InvalidInput(f"half_length must be at least 3 px, got {half_length}")
    offsets = np.arange(-half_length, half_length + 1, dtype=np.float64)
    profiles = sample_profiles(grey, pts, dirs, offsets)
    shift = np.zeros(len(pts))
    if not recentre:
        fits = fit_edge_profiles(profiles, offsets)
    else:
        # the first fit only places the second profile: 0.01 px is close enough for that
        fits = fit_edge_profiles(profiles, offsets, tol=0.01)
        # a failed first fit may have wandered off: its second profile stays where it started
        ok = fits.converged
        shift = np.where(ok, fits.position, 0.0)
        profiles = sample_profiles(grey, pts + shift[:, None] * dirs, dirs, offsets)
        start = (np.zeros(len(pts)), np.where(ok, fits.width, 1.0))
        fits = fit_edge_profiles(profiles, offsets, start=start)
    offset = shift + fits.position
    return EdgePoints(
        points=pts + offset[:, None] * dirs,
        offset=offset,
        position_std=fits.position_std,
        width=fits.width,
        contrast=fits.contrast,
        valid=_valid(fits, groups),
    )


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
    # the rays start on the coarse ellipse, near the edge at every phase of the pixel grid
    edge = refine_edge_points(grey, coarse.centre + dirs * r0[:, None], dirs, L, recentre=False)
    r = r0 + edge.offset
    sigma = edge.width * LOGISTIC_TO_GAUSS_SIGMA
    return edge.points + dirs * (sigma**2 / (2 * r))[:, None], edge.valid
