"""Calibration boards: the `--board` spec, OpenCV's board object, and finding the board's corners in a frame.

Two kinds, named as on the command line:

- `charuco:COLSxROWS:SQUARE:MARKER[:DICT]`: a ChArUco board of COLS x ROWS squares (OpenCV's
  `CharucoBoard` size), square and marker sides in metres, an ArUco dictionary (default DICT_5X5_100: not the
  table markers' DICT_4X4_50, whose ids 0-3 in the overhead camera's view would be taken for the board's).
  Corners are found with `cv2.aruco.CharucoDetector`, so a partly visible board still counts.
- `chessboard:COLSxROWS:SQUARE`: a chessboard of COLS x ROWS *inner* corners (OpenCV's `patternSize`,
  e.g. 9x6 for the classic 10 x 7 squares board), found with `cv2.findChessboardCorners` and refined
  with `cv2.cornerSubPix`; the whole board must be in view.

Board frame: origin at the board's top-left outer corner, x along the columns, y along the rows, z
into the board (away from a camera that faces it); corners lie at z = 0, in metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np


class BoardSpecError(ValueError):
    """A `--board` spec that names no board this bench can use."""


_FORMS = "charuco:COLSxROWS:SQUARE:MARKER[:DICT] or chessboard:COLSxROWS:SQUARE (sizes in metres)"


DEFAULT_DICTIONARY = "DICT_5X5_100"
"""The ChArUco board's markers unless the spec names a dictionary: not the table markers' DICT_4X4_50 (ids 0-3
lie in the overhead camera's view, and CharucoDetector would take them for the board's own ids 0-3)."""

@dataclass(frozen=True)
class BoardSpec:
    """A calibration board: its kind, size (squares for ChArUco, inner corners for a chessboard), square and
    marker sides [m] and ArUco dictionary name (ChArUco only)."""

    kind: str
    cols: int
    rows: int
    square: float
    marker: float = 0.0
    dictionary: str = "DICT_5X5_100"

    def __str__(self) -> str:
        if self.kind == "charuco":
            return f"charuco:{self.cols}x{self.rows}:{self.square:g}:{self.marker:g}:{self.dictionary}"
        return f"chessboard:{self.cols}x{self.rows}:{self.square:g}"

    @property
    def squares(self) -> tuple[int, int]:
        """The board's squares (columns, rows)."""
        return (self.cols, self.rows) if self.kind == "charuco" else (self.cols + 1, self.rows + 1)

    @property
    def size(self) -> tuple[float, float]:
        """The board's printed area, width and height [m]."""
        cols, rows = self.squares
        return cols * self.square, rows * self.square


def _positive(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise BoardSpecError(f"--board {spec}: {what} {text!r} is not a number (metres)") from None
    if not 0.0 < value < 10.0:
        raise BoardSpecError(f"--board {spec}: {what} {value:g} m is not a board size (0 < {what} < 10 m)")
    return value


def parse_board(spec: str) -> BoardSpec:
    """The board a `--board` spec names; a `BoardSpecError` saying what is wrong otherwise."""
    parts = spec.strip().split(":")
    kind = parts[0].lower()
    if kind not in ("charuco", "chessboard"):
        raise BoardSpecError(f"--board {spec}: unknown board kind {parts[0]!r}; expected {_FORMS}")
    expected = (4, 5) if kind == "charuco" else (3,)
    if len(parts) not in expected:
        raise BoardSpecError(f"--board {spec}: expected {_FORMS}")
    match = re.fullmatch(r"(\d+)[xX](\d+)", parts[1])
    if match is None:
        raise BoardSpecError(f"--board {spec}: size {parts[1]!r} is not COLSxROWS, e.g. 7x5")
    cols, rows = int(match[1]), int(match[2])
    square = _positive(parts[2], "square", spec)
    if kind == "chessboard":
        if min(cols, rows) < 3:
            raise BoardSpecError(f"--board {spec}: a chessboard needs at least 3x3 inner corners")
        if cols == rows:
            raise BoardSpecError(f"--board {spec}: a square chessboard ({cols}x{rows}) has no orientation; "
                                 "use one with different column and row counts, e.g. 9x6")
        return BoardSpec("chessboard", cols, rows, square)
    if min(cols, rows) < 3:
        raise BoardSpecError(f"--board {spec}: a ChArUco board needs at least 3x3 squares")
    marker = _positive(parts[3], "marker", spec)
    if marker >= square:
        raise BoardSpecError(f"--board {spec}: the marker ({marker:g} m) must be smaller than the square "
                             f"({square:g} m)")
    dictionary = parts[4].upper() if len(parts) == 5 else DEFAULT_DICTIONARY
    if not dictionary.startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
        raise BoardSpecError(f"--board {spec}: unknown ArUco dictionary {dictionary!r} (e.g. DICT_4X4_50)")
    size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).bytesList.shape[0]
    if cols * rows // 2 > size:
        raise BoardSpecError(f"--board {spec}: a {cols}x{rows} board has {cols * rows // 2} markers, more than "
                             f"{dictionary}'s {size}")
    return BoardSpec("charuco", cols, rows, square, marker, dictionary)


@dataclass(frozen=True)
class Detection:
    """The board's corners found in one frame: their ids (indices into `Board.corners`), board points (N, 3)
    [m] and image points (N, 2) [px]."""

    ids: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray


class Board:
    """A board of a `BoardSpec`: its corners in the board frame, its printable image, its detector."""

    #: fewest ChArUco corners a view must show to count
    MIN_CHARUCO_CORNERS = 6

    def __init__(self, spec: BoardSpec) -> None:
        self.spec = spec
        self._charuco: cv2.aruco.CharucoBoard | None = None
        if spec.kind == "charuco":
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
            self._charuco = cv2.aruco.CharucoBoard((spec.cols, spec.rows), spec.square, spec.marker, dictionary)
            self._detector = cv2.aruco.CharucoDetector(self._charuco)
            self.corners = np.asarray(self._charuco.getChessboardCorners(), dtype=float).reshape(-1, 3)
        else:
            xs, ys = np.meshgrid(np.arange(1, spec.cols + 1), np.arange(1, spec.rows + 1))
            grid = np.column_stack([xs.ravel(), ys.ravel()]) * spec.square
            self.corners = np.column_stack([grid, np.zeros(len(grid))])

    def image(self, square_px: int, margin_px: int = 0) -> np.ndarray:
        """The board as printed (grey, uint8): `square_px` pixels a square, a white margin of `margin_px` round it.

        Pixel (i, j) covers the board points [(j - margin) / s, (j + 1 - margin) / s) squares along x (and i
        along y), so board point (x, y) [m] is at texture pixel coordinate margin - 0.5 + x * s / square.
        """
        cols, rows = self.spec.squares
        size = (cols * square_px + 2 * margin_px, rows * square_px + 2 * margin_px)
        if self._charuco is not None:
            return self._charuco.generateImage(size, marginSize=margin_px, borderBits=1)
        pattern = (np.add.outer(np.arange(rows), np.arange(cols)) % 2 == 0)
        squares = np.where(pattern, 0, 255).astype(np.uint8)
        image = cv2.resize(squares, (cols * square_px, rows * square_px), interpolation=cv2.INTER_NEAREST)
        return cv2.copyMakeBorder(image, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)

    def detect(self, image: np.ndarray) -> Detection | None:
        """The board's corners in a BGR or grey frame, sub-pixel; None when the board is not seen (too few corners)."""
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if self._charuco is not None:
            corners, ids, _, _ = self._detector.detectBoard(grey)
            if ids is None or len(ids) < self.MIN_CHARUCO_CORNERS:
                return None
            if self._charuco.checkCharucoCornersCollinear(ids):
                return None
            obj, img = self._charuco.matchImagePoints(corners, ids)
            return Detection(ids.ravel().astype(int), obj.reshape(-1, 3).astype(float),
                             img.reshape(-1, 2).astype(float))
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        found, corners = cv2.findChessboardCorners(grey, (self.spec.cols, self.spec.rows), flags=flags)
        if not found:
            return None
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.001)
        corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria)
        return Detection(np.arange(len(self.corners)), self.corners.copy(), corners.reshape(-1, 2).astype(float))
