"""A robot's TCP log: what the controller says its tool centre point did, as CSV rows
``t, x, y, z, qw, qx, qy, qz`` (seconds; millimetres in the robot's base frame; the TCP's
orientation as a unit quaternion, scalar first, as ABB, KUKA (via conversion) and most
teach pendants give it). A header row names the columns; comma or semicolon separated."""

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from measurement.csv_text import decoded, delimiter, number, rows
from measurement.errors import InvalidInput

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
MAX_ROWS = 1_000_000
MAX_BYTES = 100 * 2**20
UNIT_TOLERANCE = 1e-3  # a quaternion this far from unit length is a wrong column, not rounding
# rows of one stop: the same pose (within these) and no longer gap than GAP_FACTOR times the
# log's typical row interval
STILL_MM, STILL_DEG, GAP_FACTOR = 0.05, 0.005, 3.0


@dataclass(frozen=True, eq=False)
class RobotLog:
    """times (N,) s, rising; positions (N, 3) mm; rotations: R_base_tcp of each row."""

    times: np.ndarray
    positions: np.ndarray
    rotations: Rotation
    _slerp: Slerp | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        if len(self.times) > 1:  # built once: a long log's Slerp takes a while
            object.__setattr__(self, "_slerp", Slerp(self.times, self.rotations))

    def covers(self, t: float) -> bool:
        return bool(self.times[0] <= t <= self.times[-1])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_base_tcp (3, 3), p_base_tcp (3,)) at time t, interpolated between rows
        (linearly, and along the great circle); InvalidInput outside the log."""
        if not self.covers(t):
            raise InvalidInput(
                f"the robot log runs from {self.times[0]:g} s to {self.times[-1]:g} s: it "
                f"does not cover an image taken at {t:g} s"
            )
        if self._slerp is None:
            return self.rotations.as_matrix()[0], self.positions[0]
        p = np.array([np.interp(t, self.times, self.positions[:, k]) for k in range(3)])
        return self._slerp([t]).as_matrix()[0], p

    def stops(self) -> list[float]:
        """The middle time of each stretch of two or more rows where the robot stood still
        (every row within STILL_MM and STILL_DEG of the stretch's first, none after a gap
        of more than GAP_FACTOR typical intervals); rows while it moves are no stop. A log
        of one row per stop (a teach pendant's readings) gives its rows' times."""
        typical = float(np.median(np.diff(self.times))) if len(self.times) > 1 else 0.0
        q = self.rotations.as_quat()
        still_cos = np.cos(np.deg2rad(STILL_DEG) / 2)  # |q_a . q_b| of a turn of STILL_DEG
        p, t = self.positions, self.times
        stretches: list[list[int]] = []
        for k in range(len(t)):
            if stretches:
                first, last = stretches[-1][0], stretches[-1][-1]
                near = float(np.sum((p[k] - p[first]) ** 2)) <= STILL_MM**2
                held = abs(float(q[k] @ q[first])) >= still_cos
                if near and held and t[k] - t[last] <= GAP_FACTOR * typical:
                    stretches[-1].append(k)
                    continue
            stretches.append([k])
        held = [s for s in stretches if len(s) > 1] or stretches
        return [float((self.times[s[0]] + self.times[s[-1]]) / 2) for s in held]


def parse_robot_log(content: bytes) -> RobotLog:
    """The log in ``content``; InvalidInput naming the line and the problem otherwise."""
    text = decoded(content, "robot log", MAX_BYTES)
    semicolons = delimiter(text) == ";"
    found = list(rows(text, "robot log"))
    if not found:
        raise InvalidInput("the robot log is empty")
    header = [c.strip().lower() for c in found[0][1]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InvalidInput(
            f"the robot log's header lacks {', '.join(missing)}: it needs the columns "
            f"{', '.join(COLUMNS)}"
        )
    if len(found) - 1 > MAX_ROWS:
        raise InvalidInput(f"the robot log has {len(found) - 1} rows; at most {MAX_ROWS}")
    cols = [header.index(c) for c in COLUMNS]
    values = np.zeros((len(found) - 1, len(COLUMNS)))
    lines = [line for line, _ in found[1:]]
    for n, (line, row) in enumerate(found[1:]):
        try:
            values[n] = [number(row[c], semicolons) for c in cols]
        except (ValueError, IndexError) as exc:
            raise InvalidInput(f"robot log line {line}: not {len(COLUMNS)} numbers") from exc
        if not np.isfinite(values[n]).all():
            raise InvalidInput(f"robot log line {line}: a value is not finite")
        norm = np.linalg.norm(values[n, 4:])
        if abs(norm - 1) > UNIT_TOLERANCE:
            raise InvalidInput(
                f"robot log line {line}: the quaternion (qw, qx, qy, qz) has length {norm:.4f}, "
                "not 1"
            )
    if len(values) == 0:
        raise InvalidInput("the robot log has a header but no rows")
    t = values[:, 0]
    if np.any(np.diff(t) <= 0):
        line = lines[int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1]
        raise InvalidInput(f"robot log line {line}: the times must rise")
    return RobotLog(t, values[:, 1:4], Rotation.from_quat(values[:, 4:], scalar_first=True))


def check_robot_log(content: bytes) -> None:
    """InvalidInput for a log that cannot be used (the job's submission check)."""
    parse_robot_log(content)
