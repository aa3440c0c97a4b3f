"""Which way round each camera counted a centrosymmetric board's points, pair by pair.

A chessboard with odd x odd inner corners, or a symmetric circle grid, looks the same turned
by 180 degrees in its plane, and a detector may count its points from either end. One camera
does not mind (the view's pose takes the turn), but the two views of a stereo pair must name
each point alike: a pair counted from opposite ends gives a relative pose turned by about
180 degrees. The other pairs tell which count agrees: each pair's relative pose, from the two
cameras' own per-view poses, is compared with the pose most pairs agree on, as counted and
with the second view's count reversed. A pair that agrees neither way is left out with the
reason (the board moved between the two images, or the views are not of one pose). Pairs of
any board get the same check, as counted: a pair of two different shots would otherwise
pull the pair's solution until no pair looks worse than the others.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from measurement.calibration.mono import MonoCalibration, RejectedView, View
from measurement.pose import Pose, rotation_angle_deg

# Counted from opposite ends, a pair's relative pose is off by a half turn; pairs of one rig
# agree to a fraction of a degree. Anything between is a pair that does not fit either way.
AGREE_DEG = 5.0
# Pairs of any board are checked too, for gross mismatches only (two different shots): a
# camera's own pose of a small board seen flat on may be a few degrees off, which the
# pair's epipolar check judges better.
GROSS_DEG = 20.0
HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0])


@dataclass(frozen=True, eq=False)
class OrderedPairs:
    """The pairs to solve with (second views re-counted where needed), the names of the
    re-counted pairs, and the pairs left out."""

    pairs: tuple[tuple[View, View], ...]
    reordered: tuple[str, ...]
    rejected: tuple[RejectedView, ...]


def _board_pose(cal: MonoCalibration, view: View) -> Pose | None:
    if view.name not in cal.views:
        return None
    k = cal.views.index(view.name)
    return Pose(cal.R_cam_board[k], cal.t_cam_board[k])


def _reversed_pose(pose: Pose, board: np.ndarray) -> Pose:
    """The board's pose for the points counted from the other end: object point k becomes
    point N-1-k, which is the half turn about z plus the grid's extent (the first point's
    position after the turn: x' = -x + W, y' = -y + H); board: all the target's points."""
    shift = board[-1] + board[0]
    return Pose(pose.R @ HALF_TURN_Z, pose.R @ shift + pose.t)


def counted_from_the_other_end(view: View, board: np.ndarray) -> View:
    """The view with its points counted from the board's other end: a whole view's points
    in reverse order; a view of some of the points (outlier corners left out) relabelled,
    point k as point N-1-k. board: all the target's points (N, 3)."""
    if view.ids is None:
        return View(view.name, view.image_points[::-1].copy(), view.object_points)
    ids = len(board) - 1 - view.ids
    return View(view.name, view.image_points, board[ids], ids)


def order_pairs(
    pairs: Sequence[tuple[View, View]],
    cal1: MonoCalibration,
    cal2: MonoCalibration,
    board: np.ndarray | None,
) -> OrderedPairs:
    """Each pair with its second view counted like its first (see the module's text);
    board: all the target's points (N, 3) where it is centrosymmetric, else None (the pairs
    are only checked against the relative pose most of them agree on)."""
    # per pair: the relative rotation as counted and with the second view reversed
    candidates: list[tuple[np.ndarray, np.ndarray] | None] = []
    for a, b in pairs:
        pa, pb = _board_pose(cal1, a), _board_pose(cal2, b)
        if pa is None or pb is None:
            candidates.append(None)
            continue
        as_counted = pb.R @ pa.R.T
        if board is None:
            candidates.append((as_counted, as_counted))
            continue
        candidates.append((as_counted, _reversed_pose(pb, board).R @ pa.R.T))
    hypotheses = [r for c in candidates if c is not None for r in c]
    if not hypotheses:
        return OrderedPairs(tuple(pairs), (), ())

    agree = AGREE_DEG if board is not None else GROSS_DEG

    def support(h: np.ndarray) -> tuple[int, float]:
        near = [min(rotation_angle_deg(r @ h.T) for r in c) for c in candidates if c is not None]
        return sum(d < agree for d in near), -sum(min(d, agree) for d in near)

    consensus = max(hypotheses, key=support)
    kept, reordered, rejected = [], [], []
    for (a, b), c in zip(pairs, candidates, strict=True):
        if c is None:
            kept.append((a, b))
            continue
        as_counted, reversed_ = (rotation_angle_deg(r @ consensus.T) for r in c)
        if as_counted < agree:
            kept.append((a, b))
        elif reversed_ < agree and board is not None:
            kept.append((a, counted_from_the_other_end(b, board)))
            reordered.append(f"{a.name}+{b.name}")
        else:
            rejected.append(
                RejectedView(
                    f"{a.name}+{b.name}",
                    "pair_mismatch",
                    f"the two views' board poses are {min(as_counted, reversed_):.1f} deg "
                    "from the relative pose the other pairs agree on, with the board's points "
                    "counted either way: the board moved between the two images, or they are "
                    "not one pair",
                )
            )
    return OrderedPairs(tuple(kept), tuple(reordered), tuple(rejected))
