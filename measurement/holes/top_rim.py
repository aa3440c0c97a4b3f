"""The top rim of holes in a plate with thickness: where each hole meets the top surface.

A hole in a plate of thickness T seen at an angle shows more than its top rim. Inside the
top rim lie the chamfer and, on the side away from the camera, the bore's wall, each lit
differently from the top face; the dark opening ends at the bottom rim there. An edge
fitted to the darkening follows a mix of these steps (0.1-0.3 mm of error at paper 000's
geometry, more on the side away from the camera, so that depths and diameters are biased).
Only the top rim lies on the top surface.

From an estimate of each hole in 3-D (centre, plane normal, top radius), the hole's circles
(the top rim, the chamfer's foot c below it and c narrower, the bottom rim T below it) each
project to a conic in ideal pixels. Along each edge profile, normal to the top rim's image,
the crossings with them say which transitions the profile shows and how far apart: the
chamfer's foot is visible where it lies inside the top rim's image, the bottom rim where it
lies inside the foot's (on the near side both hide under the top face). The profile is
fitted with one blurred step per visible transition: the levels between them free (variable
projection), the top rim's position s and the blur w shared by the steps, the foot at its
predicted offset from s, the bottom rim's position free (exit burrs move it). The top rim
points are the fitted s, whatever the wall and the burrs below do.
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import ndtr

from measurement.camera import CameraIntrinsics
from measurement.consistency import correlation_factor
from measurement.edges import sample_profiles
from measurement.errors import DegenerateFit
from measurement.fitting import EllipseFit, ellipse_from_conic, fit_circle, fit_rejecting_outliers
from measurement.geometry import PosedCamera
from measurement.holes.extract import MIN_RIM_POINTS, OUTLIER_SIGMAS, HoleImage, ideal_pixels
from measurement.holes.sensitivity import frame_pixels
from measurement.holes.stereo import circle_images, rays_on_plane

SEARCH_PX = 4.0  # the top rim is searched this far either side of its predicted image
MAX_ITERATIONS = 8
MERGED_PX = 0.02  # transitions closer than this to the previous one act as one step
RESOLVED_SIGMAS = 2.5  # two transitions this many blur sigmas apart are fitted apart
# Type B of a view's rim centre (px per axis) over a whole rim: the noise-free error of the
# rendered paper-000 plates (light, texture, stains, burrs; 0.0058 px RMS at 12 MP, bench)
RIM_CENTRE_SYSTEMATIC_PX = 0.006


@dataclass(frozen=True)
class HoleSection:
    """The holes' cross-section: the plate's thickness and a 45 degree chamfer at the top
    rim, that wide and deep (mm). Both 0: a thin sheet, whose holes show no bore."""

    thickness_mm: float = 0.0
    chamfer_mm: float = 0.0


@dataclass(frozen=True, eq=False)
class HoleIn3D:
    """A hole's estimate in the reference frame: its top rim's centre (3,) mm and radius
    mm, and the plate's unit normal (3,) towards the cameras."""

    centre: np.ndarray
    radius: float
    normal: np.ndarray


@dataclass(frozen=True, eq=False)
class Profiles:
    """Edge profiles about one hole's predicted top rim in one view.

    starts, directions: (M, 2) frame pixels and unit outward directions; foot, bottom: (M,)
    predicted positions (px along the profile, outward positive, the top rim at 0) of the
    chamfer's foot and of the bottom rim, NaN where hidden; radius_px: the predicted top
    rim's image radius (geometric mean of its semi-axes).
    """

    starts: np.ndarray
    directions: np.ndarray
    foot: np.ndarray
    bottom: np.ndarray
    radius_px: float


def _crossings(conic: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(M, 2) positions s (sorted, NaN where none) where the lines origins + s directions
    (M, 2 each, ideal px) cross the conic (3, 3)."""
    o = np.column_stack([origins, np.ones(len(origins))])
    d = np.column_stack([directions, np.zeros(len(directions))])
    a = np.einsum("mi,ij,mj->m", d, conic, d)
    b = 2 * np.einsum("mi,ij,mj->m", d, conic, o)
    c = np.einsum("mi,ij,mj->m", o, conic, o)
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(b * b - 4 * a * c)
        return np.sort(np.column_stack([(-b - root) / (2 * a), (-b + root) / (2 * a)]), axis=1)


def _nearest(crossings: np.ndarray, to: np.ndarray) -> np.ndarray:
    """(M,) the crossing of each row nearest ``to`` (M,) (NaN where none)."""
    pick = np.argmin(np.abs(np.nan_to_num(crossings - to[:, None], nan=np.inf)), axis=1)
    return crossings[np.arange(len(crossings)), pick]


def predict_profiles(
    camera: PosedCamera,
    frame_camera: CameraIntrinsics,
    hole: HoleIn3D,
    section: HoleSection,
    max_profiles: int,
) -> Profiles:
    """Profiles normal to the predicted image of the hole's top rim, one per pixel of its
    circumference (at most ``max_profiles``), with the transitions each will show.

    camera: the ideal camera posed in the reference frame; frame_camera: its calibrated
    intrinsics with the lens distortion, in whose pixels the profiles are sampled.
    """
    c, T = section.chamfer_mm, section.thickness_mm
    n = hole.normal
    circles = [
        (hole.centre, hole.radius),
        (hole.centre - c * n, hole.radius - c),
        (hole.centre - T * n, hole.radius - c),
    ]
    conics = [circle_images(camera, centre, n, r)[0][0] for centre, r in circles]
    # the top rim's image: an ellipse, sampled at even angles about its centre
    top = conics[0]
    centre = -np.linalg.solve(top[:2, :2], top[:2, 2])
    scale = -(centre @ top[:2, 2] + top[2, 2])  # x^T M x = scale on the ellipse, x from centre
    vals, vecs = np.linalg.eigh(top[:2, :2] / scale)
    semi = 1 / np.sqrt(vals)
    count = int(np.clip(2 * np.pi * np.sqrt(semi[0] * semi[1]), MIN_RIM_POINTS, max_profiles))
    angle = np.linspace(0, 2 * np.pi, count, endpoint=False)
    ideal = centre + (np.column_stack([np.cos(angle), np.sin(angle)]) * semi) @ vecs.T
    normal = (ideal - centre) @ (top[:2, :2] / scale)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # profiles run in frame pixels: map each start and a step along the normal there
    starts = frame_pixels(ideal, frame_camera)
    ahead = frame_pixels(ideal + 0.5 * normal, frame_camera)
    behind = frame_pixels(ideal - 0.5 * normal, frame_camera)
    directions = ahead - behind
    px_per_ideal = np.linalg.norm(directions, axis=1)
    directions /= px_per_ideal[:, None]
    # positions along a profile in frame px: ideal + s * normal / px_per_ideal
    step = normal / px_per_ideal[:, None]
    s_top = _nearest(_crossings(top, ideal, step), np.zeros(count))
    foot = _nearest(_crossings(conics[1], ideal, step), s_top) if c > 0 else s_top
    bottom = _nearest(_crossings(conics[2], ideal, step), foot) if c < T else foot
    # a transition shows only inside the one before it (outward positive: below it)
    foot_seen = foot < s_top - MERGED_PX
    bottom_seen = bottom < np.where(foot_seen, foot, s_top) - MERGED_PX
    return Profiles(
        starts + s_top[:, None] * directions,
        directions,
        np.where(foot_seen, foot - s_top, np.nan),
        np.where(bottom_seen, bottom - s_top, np.nan),
        float(np.sqrt(semi[0] * semi[1])),
    )


@dataclass(frozen=True, eq=False)
class StepFits:
    """Per profile (M,): the top rim's position (px along the profile), its standard
    deviation, the blur sigma w (px) and whether the fit holds."""

    position: np.ndarray
    position_std: np.ndarray
    width: np.ndarray
    valid: np.ndarray


def _step(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A blurred step at z (in blur sigmas): the Gaussian's integral and its density. An edge
    through a Gaussian PSF integrated over a pixel is this step of sigma^2 + 1/12 px^2."""
    return ndtr(z), np.exp(-0.5 * z * z) / np.sqrt(2 * np.pi)


def _design(
    x: np.ndarray, s: np.ndarray, w: np.ndarray, foot: np.ndarray | None, sb: np.ndarray | None
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The columns A (M, S, P) of the step model and their derivatives (M, S, P) by each
    nonlinear parameter (s, w[, sb]). Columns: 1, the top rim's step g, the top face's
    slope x g (light and texture vary across a profile; the opening does not), the foot's
    step, the bottom's step."""
    steps = [(s, True)]
    if foot is not None:
        steps.append((s + foot, True))
    if sb is not None:
        steps.append((sb, False))
    shape = (len(s), x.size, 2 + len(steps))
    A = np.zeros(shape)
    by_s, by_w = np.zeros(shape), np.zeros(shape)
    by_sb = np.zeros(shape) if sb is not None else None
    A[:, :, 0] = 1.0
    for k, (at, with_s) in enumerate(steps):
        z = (x[None, :] - at[:, None]) / w[:, None]
        g, density = _step(z)
        slope = density / w[:, None]
        col = 1 if k == 0 else k + 2  # the top face's slope rides on the first step
        A[:, :, col] = g
        by_w[:, :, col] = -slope * z
        if with_s:
            by_s[:, :, col] = -slope
        elif by_sb is not None:  # the bottom's step moves with sb alone
            by_sb[:, :, col] = -slope
        if k == 0:
            A[:, :, 2] = x[None, :] * g
            by_s[:, :, 2] = -x[None, :] * slope
            by_w[:, :, 2] = -x[None, :] * slope * z
    return A, [by_s, by_w] + ([by_sb] if by_sb is not None else [])


def _project(y: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares levels c (M, P) of y (M, S) on the columns A (M, S, P), the residuals
    (M, S) and (A^T A)^-1 (M, P, P)."""
    At = A.transpose(0, 2, 1)
    AtA = At @ A
    ridge = 1e-12 * np.trace(AtA, axis1=1, axis2=2)[:, None, None] * np.eye(A.shape[2])
    inv = np.linalg.inv(AtA + ridge)
    c = (inv @ (At @ y[..., None]))[..., 0]
    return c, y - (A @ c[..., None])[..., 0], inv


def _jacobian(
    A: np.ndarray, derivatives: list[np.ndarray], c: np.ndarray, inv: np.ndarray
) -> np.ndarray:
    """(M, S, Q) Jacobian of the projected residuals by the nonlinear parameters (Kaufman):
    -(I - A (A^T A)^-1 A^T) (dA/dtheta) c."""
    At = A.transpose(0, 2, 1)
    out = []
    for d in derivatives:
        v = d @ c[..., None]  # (M, S, 1)
        out.append((A @ (inv @ (At @ v)) - v)[..., 0])
    return np.stack(out, axis=-1)


def _solve(JtJ: np.ndarray, Jtr: np.ndarray) -> np.ndarray:
    """Batched (M, Q, Q) x = (M, Q), a whisker of damping so that a profile whose steps all
    vanish (a singular system) does not stop the batch."""
    damping = 1e-9 * np.trace(JtJ, axis1=1, axis2=2)[:, None, None] + 1e-300
    return np.linalg.solve(JtJ + damping * np.eye(JtJ.shape[1]), Jtr[..., None])[..., 0]


def fit_steps(
    profiles: np.ndarray,
    offsets: np.ndarray,
    foot: np.ndarray | None,
    bottom: np.ndarray | None,
    width: float | np.ndarray = 1.0,
    search: bool = True,
) -> StepFits:
    """Fit the top rim's position in profiles (M, S) sampled at offsets (S,) px (outward
    positive, the predicted rim at 0) with a step per visible transition: the chamfer's foot
    at ``foot`` (M,) px from the rim (fixed offset), the bottom rim starting at ``bottom``
    (M,) px (free); None where the group shows no such transition.

    ``search``: a grid search over +-SEARCH_PX finds the start (else the prediction is),
    then Gauss-Newton on the nonlinear parameters with the levels projected out (Kaufman's
    variable projection), each profile until its own step settles.
    """
    y = np.asarray(profiles, dtype=np.float64)
    x = np.asarray(offsets, dtype=np.float64)
    m = len(y)
    w = np.broadcast_to(np.asarray(width, dtype=np.float64), (m,)).copy()
    s = np.zeros(m)
    if search:  # the best top position on a one-pixel grid (bottom at its prediction)
        best_cost = np.full(m, np.inf)
        for trial in np.arange(-SEARCH_PX, SEARCH_PX + 0.5, 1.0):
            st = np.full(m, trial)
            A, _ = _design(x, st, w, foot, None if bottom is None else bottom + trial)
            cost = np.sum(_project(y, A)[1] ** 2, axis=1)
            better = cost < best_cost
            best_cost, s = np.where(better, cost, best_cost), np.where(better, st, s)
    sb = None if bottom is None else bottom + s
    converged = np.zeros(m, dtype=bool)
    active = np.arange(m)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(MAX_ITERATIONS):
            f = None if foot is None else foot[active]
            b = None if sb is None else sb[active]
            A, dA = _design(x, s[active], w[active], f, b)
            c, r, inv = _project(y[active], A)
            J = _jacobian(A, dA, c, inv)
            Jt = J.transpose(0, 2, 1)
            step = np.nan_to_num(-_solve(Jt @ J, (Jt @ r[..., None])[..., 0]))
            # each step limited to 1 px in position and a factor 2 in width
            s[active] += np.clip(step[:, 0], -1.0, 1.0)
            w[active] = np.clip(w[active] + step[:, 1], 0.5 * w[active], 2.0 * w[active])
            if sb is not None:
                sb[active] += np.clip(step[:, 2], -1.0, 1.0)
            done = np.abs(step[:, 0]) < 1e-4
            converged[active[done]] = True
            active = active[~done]
            if not active.size:
                break
        A, dA = _design(x, s, w, foot, sb)
        c, r, inv = _project(y, A)
        J = _jacobian(A, dA, c, inv)
        cost = np.sum(r**2, axis=1)
        dof = max(x.size - A.shape[2] - len(dA), 1)
        JtJ = J.transpose(0, 2, 1) @ J
        unit = np.zeros((m, JtJ.shape[1]))
        unit[:, 0] = 1.0
        std = np.sqrt(cost / dof * _solve(JtJ, unit)[:, 0])
    inside = (s > x[0] + 2 * w) & (s < x[-1] - 2 * w)
    valid = converged & inside & np.isfinite(std) & (w < 5.0) & (w > 0.25)
    return StepFits(s, std, w, valid)


def refine_top_rims(
    grey: np.ndarray,
    camera: PosedCamera,
    frame_camera: CameraIntrinsics,
    holes: Sequence[HoleIn3D],
    section: HoleSection,
    images: Sequence[HoleImage],
    half_length: int,
    max_profiles: int,
    search: bool = True,
) -> list[HoleImage | str]:
    """Each hole's image in one view fitted to its top rim (ellipse and rim points
    replaced), or why it could not be (all holes' profiles go through one fit); search:
    look for the rim +-SEARCH_PX about its prediction (needed where the 3-D estimate came
    from the openings, not from top rims).

    Two transitions closer than the blur can separate (RESOLVED_SIGMAS) cannot be told
    apart from one step between them whose place depends on the band's unknown level: where
    the bore's wall shows that narrow, the profile is left out (the sides of the hole,
    between the arc where the wall hides and the arc where it is wide); a chamfer that narrow
    is fitted as one step with the top rim and the point moved out by half its width.
    """
    predicted = [predict_profiles(camera, frame_camera, h, section, max_profiles) for h in holes]
    reaches = [
        int(
            np.clip(
                np.ceil(np.nanmax(np.r_[0.0, -p.foot, -p.bottom])) + half_length,
                half_length,
                0.7 * p.radius_px,
            )
        )
        for p in predicted
    ]
    offsets = np.arange(-max(reaches), half_length + 1, dtype=np.float64)
    samples = []
    for p, reach in zip(predicted, reaches, strict=True):
        own = sample_profiles(grey, p.starts, p.directions, offsets[offsets >= -reach])
        # beyond a hole's own reach its opening goes on: its innermost sample, repeated
        samples.append(np.pad(own, ((0, 0), (len(offsets) - own.shape[1], 0)), mode="edge"))
    y = np.vstack(samples)
    foot_all = np.concatenate([p.foot for p in predicted])
    bottom_all = np.concatenate([p.bottom for p in predicted])
    # the blur, from the profiles with one step only
    plain = np.flatnonzero(np.isnan(foot_all) & np.isnan(bottom_all))
    width = 1.0
    if plain.size >= MIN_RIM_POINTS // 2:
        first = fit_steps(y[plain], offsets, None, None, search=search)
        if first.valid.any():
            width = float(np.median(first.width[first.valid]))
    resolved = RESOLVED_SIGMAS * width
    foot = np.where(foot_all <= -resolved, foot_all, np.nan)
    merged_foot = np.nan_to_num(np.where(np.isnan(foot), foot_all, 0.0))
    wall = bottom_all - np.where(np.isfinite(foot_all), foot_all, 0.0)  # the wall's band, < 0
    bottom = np.where(wall <= -resolved, bottom_all, np.nan)
    usable = ~(np.isfinite(bottom_all) & np.isnan(bottom))
    position = np.full(len(y), np.nan)
    fitted_width = np.full(len(y), np.nan)
    ok = np.zeros(len(y), dtype=bool)
    for has_foot in (False, True):
        for has_bottom in (False, True):
            group = np.flatnonzero(
                usable & (np.isfinite(foot) == has_foot) & (np.isfinite(bottom) == has_bottom)
            )
            if not group.size:
                continue
            fits = fit_steps(
                y[group],
                offsets,
                foot[group] if has_foot else None,
                bottom[group] if has_bottom else None,
                width,
                search,
            )
            position[group], fitted_width[group] = fits.position, fits.width
            ok[group] = fits.valid
    out: list[HoleImage | str] = []
    ends = np.cumsum([len(p.starts) for p in predicted])
    for k, rows in enumerate(np.split(np.arange(len(y)), ends[:-1])):
        p, sel = predicted[k], rows[ok[rows]]
        if len(sel) < MIN_RIM_POINTS:
            out.append(
                f"only {len(sel)} of {len(rows)} profiles show the top rim (glare, or a wrong "
                "thickness_mm or chamfer_mm?)"
            )
            continue
        # a blurred disc's half-level contour lies sigma^2 / (2 r) inside its edge
        shift = position[sel] - merged_foot[sel] / 2 + fitted_width[sel] ** 2 / (2 * p.radius_px)
        points = p.starts[sel - rows[0]] + shift[:, None] * p.directions[sel - rows[0]]
        ideal = ideal_pixels(points, frame_camera)
        try:
            fit, inliers = circle_on_plane(camera, holes[k], ideal)
        except DegenerateFit as exc:
            out.append(str(exc))
            continue
        out.append(
            replace(
                images[k],
                ellipse=fit,
                rim_ideal=ideal[inliers],
                rim_px=points[inliers],
                rejected=int((~inliers).sum() + len(rows) - len(sel)),
            )
        )
    return out


def circle_on_plane(
    camera: PosedCamera, hole: HoleIn3D, rim_ideal: np.ndarray
) -> tuple[EllipseFit, np.ndarray]:
    """The image of the circle fitted to rim points (N, 2, ideal px) back-projected onto the
    hole's plane, and the inlier mask (N,).

    With the plane's normal known (from all the holes), a circle has 3 parameters where its
    image, a general ellipse, has 5: the rim's arcs between which a view shows no rim (where
    the bore's wall is too narrow to separate from it) leave an ellipse free to stretch, not
    a circle. The plane's distance does not matter: moving it scales the back-projected
    points about the camera, and the circle's centre stays on the same ray. The returned
    ellipse is the fitted circle's image; its centre's covariance comes from the circle's.
    """
    n = hole.normal
    q, u, v = rays_on_plane(camera, rim_ideal, hole.centre, n)
    # the rounds that sort out outliers need no more than 1e-7 of the radius; the last fit more
    _, inliers = fit_rejecting_outliers(
        q,
        lambda p: fit_circle(p, tol=1e-7),
        lambda c, p: np.hypot(*(p - c.centre).T) - c.radius,
        sigmas=OUTLIER_SIGMAS,
    )
    if inliers.sum() < MIN_RIM_POINTS:
        raise DegenerateFit(f"only {int(inliers.sum())} rim points agree on one circle")
    circle = fit_circle(q[inliers], tol=1e-10)
    circle_cov = circle.covariance * correlation_factor(circle.residuals)

    def image(params: np.ndarray) -> np.ndarray:
        """(cx, cy, a, b, angle) of the image of the circle (u, v, r) on the plane."""
        centre = hole.centre + params[0] * u + params[1] * v
        C = circle_images(camera, centre, n, params[2])[0][0]
        return ellipse_from_conic(
            np.array([C[0, 0], 2 * C[0, 1], C[1, 1], 2 * C[0, 2], 2 * C[1, 2], C[2, 2]])
        )

    params = np.array([*circle.centre, circle.radius])
    values = image(params)
    steps = np.sqrt(np.maximum(np.diag(circle_cov), 1e-18))
    J = np.column_stack(
        [
            (image(params + h * e) - image(params - h * e)) / (2 * h)
            for h, e in zip(steps, np.eye(3), strict=True)
        ]
    )
    scale = float(np.mean(J[2:4, 2]))  # the semi-axes' px per mm of radius, here
    covariance = J @ circle_cov @ J.T
    covariance[:2, :2] += rim_systematic_px(angles_of(q[inliers] - circle.centre)) ** 2 * np.eye(2)
    fit = EllipseFit(
        values[:2],
        float(values[2]),
        float(values[3]),
        float(values[4]),
        covariance,
        circle.residuals * scale,
    )
    return fit, inliers


def angles_of(vectors: np.ndarray) -> np.ndarray:
    """(N,) directions rad of vectors (N, 2)."""
    return np.arctan2(vectors[:, 1], vectors[:, 0])


def rim_systematic_px(angles: np.ndarray) -> float:
    """Type B standard uncertainty (px, per axis) of a view's rim centre for rim points at
    ``angles`` (N,) rad: RIM_CENTRE_SYSTEMATIC_PX over a whole rim, more where the points
    cover less of it (sqrt(2 pi / covered angle)).

    Light, texture, stains and burrs bias a rim's edges over long arcs alike; a fit's
    residuals show those biases only in part (the centre's own share, the first harmonic of
    the bias around the rim, is what the fit takes out). ``python -m bench holes`` measures
    the centre's error of noise-free renders.
    """
    gaps = np.diff(
        np.sort(np.mod(angles, 2 * np.pi)), append=2 * np.pi + np.min(np.mod(angles, 2 * np.pi))
    )
    covered = 2 * np.pi - float(np.max(gaps)) if len(angles) > 1 else 0.0
    return RIM_CENTRE_SYSTEMATIC_PX * float(np.sqrt(2 * np.pi / max(covered, np.pi / 4)))
