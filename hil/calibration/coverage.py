"""What the kept views of a camera calibration cover: the image (a grid of cells the board's corners fell in) and
the board's tilt (bins of its tilt about its own x and y axes), the rule that keeps a view only when it adds to
either, the compact text map printed as the views come in, and the missing view named when coverage is short.

A view's tilt is the angle between the board's normal and the camera's optical axis, split into the tilt about
the board's x axis (its top or bottom toward the camera) and about its y axis (a side toward the camera), from
`cv2.solvePnP` with the camera's current intrinsics (the bench file's: a 10 % wrong focal length moves a 30 deg
tilt by a few degrees, which does not change what the view adds). A board parallel to the image (no tilt) leaves
the focal length undetermined, wherever it is in the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from hil.calibration.board import Detection

#: the image grid (columns, rows) of the coverage map
GRID = (8, 6)
#: width of a tilt bin [deg] and the largest tilt binned (beyond: the last bin)
TILT_BIN_DEG, TILT_MAX_DEG = 10.0, 60.0
#: the tilt about each board axis some view must exceed [deg]
MIN_TILT_DEG = 20.0

_EDGES = {"left edge": (slice(None), 0), "right edge": (slice(None), -1), "top edge": (0, slice(None)),
          "bottom edge": (-1, slice(None))}
_CORNERS = {"top-left corner": (0, 0), "top-right corner": (0, -1), "bottom-left corner": (-1, 0),
            "bottom-right corner": (-1, -1)}


def board_tilt(detection: Detection, matrix: np.ndarray, dist: np.ndarray) -> tuple[float, float]:
    """The board's tilt about its x and y axes [rad] in a view (0, 0: parallel to the image)."""
    ok, rvec, _ = cv2.solvePnP(detection.object_points.astype(np.float64), detection.image_points.astype(np.float64),
                               matrix, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, _ = cv2.solvePnP(detection.object_points, detection.image_points, matrix, dist)
    rotation, _ = cv2.Rodrigues(rvec)
    axis = rotation.T @ np.array([0.0, 0.0, 1.0])  # the optical axis in the board frame
    return math.atan2(axis[1], axis[2]), math.atan2(-axis[0], axis[2])


def _tilt_bin(angle: float) -> int:
    deg = max(-TILT_MAX_DEG, min(TILT_MAX_DEG - 1e-9, math.degrees(angle)))
    return int((deg + TILT_MAX_DEG) // TILT_BIN_DEG)


@dataclass(frozen=True)
class Gain:
    """What a view adds: image cells no kept view covers, and whether its tilt bin is new."""

    cells: int
    new_tilt: bool

    def __bool__(self) -> bool:
        return self.cells > 0 or self.new_tilt


@dataclass
class Coverage:
    """The kept views' coverage of an image of `size` (width, height) [px]."""

    size: tuple[int, int]
    cells: np.ndarray = field(init=False)
    tilts: np.ndarray = field(init=False)
    views: int = 0
    max_tilt: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def __post_init__(self) -> None:
        self.cells = np.zeros((GRID[1], GRID[0]), int)
        n = int(2 * TILT_MAX_DEG / TILT_BIN_DEG)
        self.tilts = np.zeros((n, n), int)

    def _cells_of(self, detection: Detection) -> np.ndarray:
        w, h = self.size
        cols = np.clip((detection.image_points[:, 0] / w * GRID[0]).astype(int), 0, GRID[0] - 1)
        rows = np.clip((detection.image_points[:, 1] / h * GRID[1]).astype(int), 0, GRID[1] - 1)
        seen = np.zeros_like(self.cells, bool)
        seen[rows, cols] = True
        return seen

    def gain(self, detection: Detection, tilt: tuple[float, float]) -> Gain:
        """What keeping this view would add."""
        seen = self._cells_of(detection)
        return Gain(int(np.count_nonzero(seen & (self.cells == 0))), bool(self.tilts[_tilt_bin(tilt[0]),
                                                                                      _tilt_bin(tilt[1])] == 0))

    def add(self, detection: Detection, tilt: tuple[float, float]) -> None:
        """Count a kept view."""
        self.cells += self._cells_of(detection)
        self.tilts[_tilt_bin(tilt[0]), _tilt_bin(tilt[1])] += 1
        self.views += 1
        self.max_tilt = [max(self.max_tilt[0], abs(tilt[0])), max(self.max_tilt[1], abs(tilt[1]))]

    def missing(self, min_views: int) -> str | None:
        """The first view a well-conditioned calibration still lacks, as a sentence; None when nothing is missing."""
        if self.views < min_views:
            return (f"only {self.views} view{'s' if self.views != 1 else ''} added coverage, at least {min_views} "
                    "are needed: keep moving the board through the whole view")
        for name, where in {**_EDGES, **_CORNERS}.items():
            if not self.cells[where].any():
                return f"no view covers the image's {name}: hold the board so that it reaches the {name}"
        for axis, what in ((0, "its top or bottom"), (1, "its left or right side")):
            if math.degrees(self.max_tilt[axis]) <= MIN_TILT_DEG:
                return (f"no view tilts the board about its {'xy'[axis]} axis by more than {MIN_TILT_DEG:g} deg "
                        f"(the most is {math.degrees(self.max_tilt[axis]):.0f} deg): turn {what} toward the camera")
        return None

    def text_map(self) -> str:
        """The coverage as a few lines of text: views per image cell ('.' none, '#' ten or more), then views per
        tilt bin about each board axis from -60 to +60 deg."""

        def digit(n: int) -> str:
            return "." if n == 0 else str(n) if n < 10 else "#"

        rows = ["image  +" + "-" * GRID[0] + "+"]
        rows += ["       |" + "".join(digit(int(n)) for n in row) + "|" for row in self.cells]
        rows.append("       +" + "-" * GRID[0] + "+")
        for axis, name in ((1, "tilt x"), (0, "tilt y")):
            counts = self.tilts.sum(axis=axis)
            half = len(counts) // 2
            rows.append(f"{name} -{TILT_MAX_DEG:g} " + "".join(digit(int(n)) for n in counts[:half]) + "|" +
                        "".join(digit(int(n)) for n in counts[half:]) + f" +{TILT_MAX_DEG:g} deg")
        return "\n".join(rows)
