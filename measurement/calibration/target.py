"""Calibration target specifications and their object points (target frame, mm)."""

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from measurement.errors import InvalidInput

TargetKind = Literal["chessboard", "circles", "asymmetric_circles", "charuco"]
CHARUCO_DICTIONARY = cv2.aruco.DICT_5X5_100


@dataclass(frozen=True)
class TargetSpec:
    """cols x rows inner corners (chessboard, ChArUco) or dots (grids), in OpenCV's
    patternSize order; pitch (square or dot spacing), dot radius and ArUco marker side in mm;
    thickness: the target's height above the surface it lies on (reference-plane
    calibration). ChArUco boards use the 5x5 dictionary of 100 markers, first marker in the
    top-left white square, as OpenCV's CharucoBoard draws them."""

    kind: TargetKind = "chessboard"
    cols: int = 9
    rows: int = 6
    pitch_mm: float = 25.0
    thickness_mm: float = 0.0
    dot_radius_mm: float | None = None
    marker_mm: float | None = None

    def __post_init__(self) -> None:
        if self.cols < 2 or self.rows < 2:
            raise InvalidInput("a target needs at least 2 x 2 points")
        if self.kind in ("chessboard", "charuco") and min(self.cols, self.rows) < 3:
            raise InvalidInput("a chessboard needs at least 3 x 3 inner corners (OpenCV's finders)")
        if self.pitch_mm <= 0 or self.thickness_mm < 0:
            raise InvalidInput("pitch must be positive and thickness not negative")
        if self.dot_radius_mm is not None and (
            self.kind not in ("circles", "asymmetric_circles")
            or not 0 < self.dot_radius_mm < self.pitch_mm / 2
        ):
            raise InvalidInput(
                "dot_radius_mm belongs to circle grids and must be below half the pitch"
            )
        if self.marker_mm is not None and (
            self.kind != "charuco" or not 0 < self.marker_mm < self.pitch_mm
        ):
            raise InvalidInput(
                "marker_mm belongs to ChArUco boards and must be below the square size (pitch_mm)"
            )

    @property
    def pattern_size(self) -> tuple[int, int]:
        return self.cols, self.rows

    def object_points(self) -> np.ndarray:
        """(rows * cols, 3) float64 mm, z = 0, in the order OpenCV's detectors report.

        Chessboards: inner corner (j, i) at (j * pitch, i * pitch). Asymmetric grids follow
        OpenCV's sample: (2 j + i mod 2) * pitch, i * pitch. ChArUco: OpenCV's corner k,
        ((j + 1) * pitch, (i + 1) * pitch) for k = i * cols + j.
        """
        if self.kind == "charuco":
            return np.asarray(self.charuco_board().getChessboardCorners(), dtype=np.float64)
        j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x = (
            (2 * j + i % 2) * self.pitch_mm
            if self.kind == "asymmetric_circles"
            else (j * self.pitch_mm)
        )
        return np.column_stack([x.ravel(), i.ravel() * self.pitch_mm, np.zeros(j.size)]).astype(
            np.float64
        )

    def bounds(self) -> tuple[float, float, float, float]:
        """Printed extent (xmin, xmax, ymin, ymax): the pattern plus a white margin."""
        pts = self.object_points()
        m = self.pitch_mm * {"chessboard": 2.0, "charuco": 1.5}.get(self.kind, 1.5)
        return (pts[:, 0].min() - m, pts[:, 0].max() + m, pts[:, 1].min() - m, pts[:, 1].max() + m)

    def charuco_board(self) -> "cv2.aruco.CharucoBoard":
        """OpenCV's board of (cols + 1) x (rows + 1) squares, origin at its outer corner."""
        marker = self.marker_mm or 0.7 * self.pitch_mm
        dictionary = cv2.aruco.getPredefinedDictionary(CHARUCO_DICTIONARY)
        return cv2.aruco.CharucoBoard(
            (self.cols + 1, self.rows + 1), self.pitch_mm, marker, dictionary
        )

    @property
    def centrosymmetric(self) -> bool:
        """A board that looks the same turned by 180 degrees: its orientation is ambiguous."""
        if self.kind == "charuco":
            return False  # the markers name every corner
        if self.kind != "chessboard":
            return self.kind == "circles"
        # (cols + 1) x (rows + 1) squares: turning by 180 degrees keeps each square's colour
        # exactly when cols + rows is even
        return (self.cols + self.rows) % 2 == 0
