"""The quality report: what a calibration's residuals, coverage, tilts and parameter
uncertainties say, a verdict (good / usable / poor) with the rule that decided it, and advice.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from measurement.calibration.mono import MonoCalibration
from measurement.calibration.projection_uncertainty import projection_sigma

GRID = (8, 6)  # coverage cells across, down
TILTED_DEG = 15.0
# leave-one-view-out spread over the formal sigma: beyond chance (ViewJackknife.disagrees)
# the views disagree more than their residuals say, and beyond this far (the stated sigmas
# are the larger already; the verdict says so)
SCATTER_POOR = 4.0
GOOD_VIEWS = 10
GOOD_COVERAGE = 0.65  # of the GRID cells, for a good verdict
CORNERS_DROPPED_USABLE = 0.02  # outlier corners beyond this share: the target or detection
EXTRAPOLATES_PX = 0.5  # a ray's sigma beyond this (and 3 times the middle's): advice
REGIONS = (
    "upper-left",
    "top",
    "upper-right",
    "left",
    "centre",
    "right",
    "lower-left",
    "bottom",
    "lower-right",
)


@dataclass(frozen=True, eq=False)
class Quality:
    verdict: str  # good | usable | poor
    rule: str
    advice: tuple[str, ...]
    rms: float
    view_rms: dict[str, float]
    tilt_deg: dict[str, float]
    coverage: float  # fraction of GRID cells that hold a target point
    coverage_grid: np.ndarray  # (rows, cols) point counts
    std: dict[str, float]
    rejected: tuple[tuple[str, str, str], ...]  # (view, reason, detail)
    # x (nx,), y (ny,) px and sigma (ny, nx) px: how far a pixel's ray is uncertain
    # (measurement.calibration.projection_uncertainty); None without a covariance
    projection_sigma: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def coverage_grid(points: Sequence[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    """Counts of target points per cell of a GRID over the image; points: arrays (N, 2) px."""
    cols, rows = GRID
    grid = np.zeros((rows, cols), dtype=int)
    if points:
        p = np.concatenate(points)
        ix = np.clip((p[:, 0] / size[0] * cols).astype(int), 0, cols - 1)
        iy = np.clip((p[:, 1] / size[1] * rows).astype(int), 0, rows - 1)
        np.add.at(grid, (iy, ix), 1)
    return grid


def tilt_deg(R_cam_board: np.ndarray) -> float:
    """Angle between the target's normal and the optical axis."""
    return float(np.degrees(np.arccos(min(abs(R_cam_board[2, 2]), 1.0))))


def _uncovered_regions(grid: np.ndarray) -> list[str]:
    rows, cols = grid.shape
    out = []
    for k, name in enumerate(REGIONS):
        r, c = divmod(k, 3)
        cell = grid[r * rows // 3 : (r + 1) * rows // 3, c * cols // 3 : (c + 1) * cols // 3]
        if (cell > 0).mean() < 0.5:
            out.append(name)
    return out


def _percent(fraction: float) -> str:
    """Rounded down, so that a miss reads as a miss (64.6 % is not "65 %")."""
    return f"{np.floor(fraction * 1000 + 1e-6) / 10:g} %"


def assess(cal: MonoCalibration, size: tuple[int, int], points: Sequence[np.ndarray]) -> Quality:
    """Judge a mono calibration; points: the kept views' image points."""
    grid = coverage_grid(points, size)
    cover = float((grid > 0).mean())
    tilts = {n: tilt_deg(R) for n, R in zip(cal.views, cal.R_cam_board, strict=True)}
    tilted = sum(t > TILTED_DEG for t in tilts.values())
    f = cal.intrinsics.camera_matrix[0, 0]
    rel_f = cal.std.get("fx", 0.0) / f
    n_views, n_rejected = len(cal.views), len(cal.rejected)
    advice = [f"cover the {r} of the image" for r in _uncovered_regions(grid)]
    if tilted < 3:
        advice.append(
            "add views tilted 20-45 degrees about both axes (only "
            f"{tilted} views are tilted more than {TILTED_DEG:.0f} degrees)"
        )
    if n_views < GOOD_VIEWS:
        advice.append(
            f"add views: {n_views} were usable; 6 let leaving one out check the stated "
            f"sigmas and {GOOD_VIEWS} or more (tilted, reaching the edges) let it hold"
        )
    n_corners = sum(len(r) for r in cal.residuals)
    n_dropped = sum(len(ids) for ids in cal.corner_outliers.values())
    dropped = n_dropped / max(n_corners + n_dropped, 1)
    if n_dropped:
        advice.append(
            f"{n_dropped} corners of {len(cal.corner_outliers)} views were left out as "
            f"outliers ({', '.join(sorted(cal.corner_outliers))}): check those views for "
            "glare, dirt or damage on the target"
        )
    blurred = [r.name for r in cal.rejected if r.reason == "blurred"]
    if blurred:
        advice.append(f"retake the blurred views ({', '.join(blurred)})")
    ratio = cal.jackknife.ratio if cal.jackknife is not None else None
    disagree = cal.jackknife is not None and cal.jackknife.disagrees
    if disagree:
        advice.append(
            f"the views disagree {ratio:.1f} times more than their residuals say (leaving one "
            "out moves the result that much): the stated sigmas are raised to match; if the "
            "residual vectors show a pattern, try a model with more terms; check that the "
            "board is flat and held still, and add views to average it out"
        )
    check = cal.model_check
    richer = check is not None and check.richer_fits_better
    degenerate = check.degenerate if check is not None else None
    if richer and check is not None:
        advice.append(
            f"calibrate with the {check.richer} model: its extra terms fit these views "
            f"significantly better (RMS {cal.rms:.3f} -> {check.rms_px:.3f} px, F test p = "
            f"{check.p_value:.1g}), so this model leaves a distortion it cannot follow"
        )
    if degenerate is not None:
        advice.append(
            "use pinhole_k3 unless the lens needs more: the rational model's numerator and "
            f"denominator cancel here (largest coefficient {degenerate:.1f}), so its terms "
            "mean nothing outside the views"
        )
    sigma_map = projection_sigma(cal.intrinsics)
    if sigma_map is not None:
        sigma = sigma_map[2]
        inner = sigma[
            sigma.shape[0] // 4 : -sigma.shape[0] // 4, sigma.shape[1] // 4 : -sigma.shape[1] // 4
        ]
        if sigma.max() > EXTRAPOLATES_PX and sigma.max() > 3 * float(np.median(inner)):
            advice.append(
                f"a pixel's ray is uncertain by up to {sigma.max():.2f} px towards the image's "
                f"edges against {float(np.median(inner)):.2f} px in its middle: the lens model "
                "extrapolates there; add views whose target reaches the edges and corners"
            )
    if cal.rms > 0.5:
        advice.append(
            f"check the target's print and flatness and the lens focus (RMS {cal.rms:.2f} px)"
        )
    # fewer views may determine the model (FitOptions.min_views) but cannot check its sigmas
    rules_poor = [
        (
            n_views < 6,
            f"only {n_views} usable views (6 or more, so that leaving one out can check the "
            "stated sigmas)",
        ),
        (cal.rms > 1.0, f"RMS {cal.rms:.2f} px exceeds 1 px"),
        (cover < 0.35, f"targets cover {_percent(cover)} of the image (35 % or more needed)"),
        (rel_f > 0.01, f"focal length uncertain by {rel_f:.2%} (1 % at most)"),
        (
            ratio is not None and ratio > SCATTER_POOR,
            f"leaving one view out moves the result {ratio or 0:.1f} times its formal sigma "
            f"({SCATTER_POOR:.0f} at most)",
        ),
    ]
    rules_usable = [
        (
            cover < GOOD_COVERAGE,
            f"targets cover {_percent(cover)} of the image ({_percent(GOOD_COVERAGE)} for good)",
        ),
        (tilted < 3, f"{tilted} tilted views (3 or more for good)"),
        (cal.rms > 0.5, f"RMS {cal.rms:.2f} px exceeds 0.5 px"),
        (rel_f > 0.002, f"focal length uncertain by {rel_f:.2%} (0.2 % for good)"),
        (
            disagree,
            f"leaving one view out moves the result {ratio or 0:.1f} times its formal sigma "
            "(more than chance explains)",
        ),
        (richer, f"a richer model ({check.richer if check else ''}) fits significantly better"),
        (degenerate is not None, f"degenerate rational coefficients ({degenerate or 0:.1f})"),
        (
            n_rejected > 0.3 * (n_views + n_rejected),
            f"{n_rejected} of {n_views + n_rejected} views rejected",
        ),
        (
            dropped > CORNERS_DROPPED_USABLE,
            f"{_percent(dropped)} of the corners were outliers "
            f"({_percent(CORNERS_DROPPED_USABLE)} at most for good)",
        ),
    ]
    verdict, rule = (
        "good",
        (
            f"RMS {cal.rms:.3f} px, coverage {_percent(cover)}, {tilted} tilted "
            f"views, focal length uncertain by {rel_f:.3%}"
        ),
    )
    for level, rules in (("usable", rules_usable), ("poor", rules_poor)):
        fired = [text for cond, text in rules if cond]
        if fired:
            verdict, rule = level, "; ".join(fired)
    return Quality(
        verdict,
        rule,
        tuple(advice),
        cal.rms,
        dict(zip(cal.views, cal.view_rms, strict=True)),
        tilts,
        cover,
        grid,
        dict(cal.std),
        tuple((r.name, r.reason, r.detail) for r in cal.rejected),
        sigma_map,
    )
