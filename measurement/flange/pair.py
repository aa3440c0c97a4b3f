"""One stereo pair of the flange: the ring found in both frames, its pose by the recipe's
method, and by the other where the recipe cross-checks."""

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from measurement.consistency import Consistency
from measurement.errors import MeasurementError
from measurement.flange.circle3d import PosedCamera, Ring3D, RingView, fit_ring
from measurement.flange.edges import ring_edges
from measurement.flange.paper import PaperPose, paper_pose
from measurement.flange.pose import FlangePose
from measurement.flange.recipe import FlangePoseParams
from measurement.flange.segment import find_ring
from measurement.progress import StageClock


@dataclass(frozen=True, eq=False)
class PairResult:
    """The pose by the recipe's method; the other method's (``other``) or why it failed
    (``other_error``; both None without a cross-check); the 3D circle fit and the views it
    was fitted to (None where the method is the paper's and the cross-check off);
    inflation and warning: how much the pose's own u grew, and why, where the cross-check
    rejected it."""

    pose: FlangePose
    other: FlangePose | None
    other_error: str | None
    ring: Ring3D | None
    views: tuple[RingView, ...]
    inflation: float = 1.0
    warning: str | None = None


def checked_by_circle(
    paper: FlangePose, circle: FlangePose
) -> tuple[FlangePose, float, str | None]:
    """The paper's pose checked against the 3D circle of the same pair (its u a tenth of the
    paper's or less: a reference, as a job's own redundancy is): the centres' difference
    (chi-square on 3 degrees of freedom) and the normals' (on 2) against the two fits' own
    covariances (the calibration they share cancels in the difference). Where a test
    rejects (measurement.consistency), that block of the paper's own covariance grows by
    its Birge ratio. Returns the pose, the larger factor and the reason (None: agreed)."""
    p, c = paper.without_calibration(), circle.without_calibration().in_tangent(paper.tangent)
    d_centre = p.centre - c.centre
    d_normal = paper.tangent @ (c.normal - p.normal)  # the step from the paper's normal
    checks = [
        Consistency(
            f"the paper's {what} against the 3D circle's",
            float(d @ np.linalg.solve(p.covariance[k, k] + c.covariance[k, k], d)),
            len(d),
        )
        for what, d, k in (
            ("centre", d_centre, slice(0, 3)),
            ("normal", d_normal, slice(3, 5)),
        )
    ]
    factors = np.array([checks[0].factor] * 3 + [checks[1].factor] * 2)
    if np.all(factors == 1.0):
        return paper, 1.0, None
    cal = paper.calibration if paper.calibration is not None else 0.0
    grown = replace(paper, covariance=p.covariance * np.outer(factors, factors) + cal)
    warning = "; ".join(w for check in checks if (w := check.warning()) is not None)
    return grown, float(factors.max()), warning


def _circle(
    frames: Mapping[str, np.ndarray],
    params: FlangePoseParams,
    cameras: tuple[PosedCamera, PosedCamera],
    calibration_covariance: np.ndarray | None,
    clock: StageClock,
    stage: str,
) -> tuple[Ring3D, tuple[RingView, ...]]:
    views = []
    with clock.stage(f"{stage}.edges"):
        for role, camera in zip(params.roles, cameras, strict=True):
            edges = ring_edges(frames[role], find_ring(frames[role], params.colours))
            for name, contour in (("inner", edges.inner), ("outer", edges.outer)):
                if contour.sigma_px > params.max_ellipse_rms_px:
                    raise MeasurementError(
                        f"camera '{role}': the ring's {name} edge scatters "
                        f"{contour.sigma_px:.2f} px RMS about its ellipse (limit "
                        f"{params.max_ellipse_rms_px} px): dirt, glare or a damaged ring?"
                    )
            views.append(RingView(camera, edges.inner, edges.outer))
    with clock.stage(f"{stage}.circle"):
        ring = fit_ring(views, calibration_covariance)
    worst = max(ring.rms_ratio)
    if worst > params.max_fit_ratio:
        raise MeasurementError(
            f"the two views disagree on the ring's pose: one 3D circle fits their edges "
            f"{worst:.1f}x worse than each view's own ellipses (limit {params.max_fit_ratio}); "
            "has a camera moved since the calibration?"
        )
    return ring, tuple(views)


def measure_pair(
    frames: Mapping[str, np.ndarray],
    params: FlangePoseParams,
    cameras: tuple[PosedCamera, PosedCamera],
    calibration_covariance: np.ndarray | None,
    clock: StageClock,
    stage: str,
) -> PairResult:
    """The pair's pose; MeasurementError with the reason where the recipe's method refuses
    it (a failing cross-check is reported, not raised)."""

    def circle() -> tuple[Ring3D, tuple[RingView, ...]]:
        return _circle(frames, params, cameras, calibration_covariance, clock, stage)

    def paper() -> PaperPose:
        with clock.stage(f"{stage}.paper"):
            pair = (frames[params.roles[0]], frames[params.roles[1]])
            rng = np.random.default_rng(0)  # the same pair gives the same plane
            return paper_pose(pair, cameras, params.colours, params.disparities, rng)

    fitted, planar, other_error = None, None, None
    if params.method == "circle_3d":
        fitted = circle()
    else:
        planar = paper()
    if params.cross_check:
        try:
            if fitted is None:
                fitted = circle()
            else:
                planar = paper()
        except MeasurementError as exc:
            other_error = str(exc)
    ring, views = fitted if fitted is not None else (None, ())
    poses = {
        "circle_3d": FlangePose.of_ring(ring) if ring is not None else None,
        "paper": FlangePose.of_paper(planar, ring) if planar is not None else None,
    }
    pose = poses.pop(params.method)
    assert pose is not None
    other = next(iter(poses.values()))
    inflation, warning = 1.0, None
    if pose.method == "paper" and other is not None:
        pose, inflation, warning = checked_by_circle(pose, other)
    return PairResult(pose, other, other_error, ring, views, inflation, warning)
