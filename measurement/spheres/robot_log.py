"""A robot's TCP log: what the controller says its tool centre point did, as CSV rows
``t, x, y, z, qw, qx, qy, qz`` (seconds; millimetres in the robot's base frame; the TCP's
orientation as a unit quaternion, scalar first, as ABB, KUKA (via conversion) and most
teach pendants give it). A header row names the columns; comma or semicolon separated."""

import csv
import io
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from measurement.errors import InvalidInput

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
MAX_ROWS = 1_000_000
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
        if len(self.times) == 1:
            return self.rotations.as_matrix()[0], self.positions[0]
        p = np.array([np.interp(t, self.times, self.positions[:, k]) for k in range(3)])
        return Slerp(self.times, self.rotations)([t]).as_matrix()[0], p

    def stops(self) -> list[float]:
        """The middle time of each stretch of rows where the robot stood still: a log of
        one row per stop (a teach pendant's readings) gives its rows' times."""
        if len(self.times) == 1:
            return [float(self.times[0])]
        gaps = np.diff(self.times)
        typical = float(np.median(gaps))
        moved = np.linalg.norm(np.diff(self.positions, axis=0), axis=1) > STILL_MM
        turn = (self.rotations[1:] * self.rotations[:-1].inv()).magnitude()
        new = moved | (np.rad2deg(turn) > STILL_DEG) | (gaps > GAP_FACTOR * typical)
        starts = np.r_[0, np.flatnonzero(new) + 1]
        ends = np.r_[starts[1:], len(self.times)]
        return [
            float((self.times[a] + self.times[b - 1]) / 2)
            for a, b in zip(starts, ends, strict=True)
        ]


def _rows(content: bytes) -> list[list[str]]:
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInput("the robot log is not UTF-8 text (a CSV file is expected)") from exc
    if "\x00" in text:
        raise InvalidInput("the robot log is not text (a CSV file is expected)")
    delimiter = (
        ";" if text.split("\n", 1)[0].count(";") > text.split("\n", 1)[0].count(",") else ","
    )
    return [
        r for r in csv.reader(io.StringIO(text), delimiter=delimiter) if any(c.strip() for c in r)
    ]


def parse_robot_log(content: bytes) -> RobotLog:
    """The log in ``content``; InvalidInput naming the line and the problem otherwise."""
    rows = _rows(content)
    if not rows:
        raise InvalidInput("the robot log is empty")
    header = [c.strip().lower() for c in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InvalidInput(
            f"the robot log's header lacks {', '.join(missing)}: it needs the columns "
            f"{', '.join(COLUMNS)}"
        )
    if len(rows) - 1 > MAX_ROWS:
        raise InvalidInput(f"the robot log has {len(rows) - 1} rows; at most {MAX_ROWS}")
    cols = [header.index(c) for c in COLUMNS]
    values = np.zeros((len(rows) - 1, len(COLUMNS)))
    for n, row in enumerate(rows[1:]):
        line = n + 2
        try:
            values[n] = [float(row[c]) for c in cols]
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
        line = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 3
        raise InvalidInput(f"robot log line {line}: the times must rise")
    return RobotLog(t, values[:, 1:4], Rotation.from_quat(values[:, 4:], scalar_first=True))


def check_robot_log(content: bytes) -> None:
    """InvalidInput for a log that cannot be used (the job's submission check)."""
    parse_robot_log(content)
