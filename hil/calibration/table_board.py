"""The hand-eye calibration board flat on the table: a grid of ArUco markers (OpenCV's GridBoard).

4 x 3 markers of DICT_4X4_50, ids 10-21 (clear of the table-calibration markers 0-3 of
`DEFAULT_MARKERS`), 30 mm squares 6 mm apart, lying face up with its centre at `centre` on the
table. The board frame is OpenCV's: origin at the first marker's top-left corner, x along a marker
row, y down the columns, z into the table (a right-handed frame seen from above). `markers()` are
the same squares as the work cell's `Marker`s, so that the emulated bench paints the board the
camera then detects; `detect_pose` finds the board's pose in a camera image (ArucoDetector,
`matchImagePoints`, `solvePnP`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from sim_backends.workcell.layout import DEFAULT_MARKERS, Marker

#: the board's layout: markers across and down, side and gap [m], first id
BOARD_SIZE = (4, 3)
MARKER_SIDE = 0.030
MARKER_GAP = 0.006
FIRST_ID = 10
#: fewest markers a view must show for its pose to count
MIN_MARKERS = 4


class BoardNotSeen(RuntimeError):
    """The gripper camera's image shows too little of the board for a pose."""


@dataclass(frozen=True)
class BoardPose:
    """The board's pose in the camera frame (4x4 camera_from_board), the markers it used, the rms
    reprojection error [px]."""

    camera_from_board: np.ndarray
    marker_ids: tuple[int, ...]
    rms_px: float


@dataclass(frozen=True)
class TableBoard:
    """The ArUco grid board on the table: its layout, its centre [m] and yaw [rad] on the table.

    `yaw` is the world direction of the board's y axis (down its columns); its x axis (along a
    row) points 90 deg counter-clockwise from it, as a `Marker`'s image right does.
    """

    centre: tuple[float, float] = (0.30, 0.0)
    yaw: float = 0.0
    size: tuple[int, int] = BOARD_SIZE
    side: float = MARKER_SIDE
    gap: float = MARKER_GAP
    first_id: int = FIRST_ID
    _board: cv2.aruco.GridBoard = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        taken = {m.id for m in DEFAULT_MARKERS}
        ids = np.arange(self.first_id, self.first_id + self.size[0] * self.size[1], dtype=np.int32)
        if taken & set(ids.tolist()):
            raise ValueError(f"board marker ids {ids[0]}-{ids[-1]} clash with the table markers {sorted(taken)}")
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
        if ids[-1] >= dictionary.bytesList.shape[0]:
            raise ValueError(f"board marker ids {ids[0]}-{ids[-1]}: DICT_4X4_50 has ids 0-49")
        board = cv2.aruco.GridBoard(self.size, self.side, self.gap, dictionary, ids)
        object.__setattr__(self, "_board", board)

    @property
    def board(self) -> cv2.aruco.GridBoard:
        """The OpenCV board."""
        return self._board

    @property
    def ids(self) -> tuple[int, ...]:
        """The markers' ids, in the board's order."""
        return tuple(int(i) for i in self._board.getIds().ravel())

    @property
    def extent(self) -> tuple[float, float]:
        """The board's width (x) and height (y) [m]."""
        nx, ny = self.size
        return nx * self.side + (nx - 1) * self.gap, ny * self.side + (ny - 1) * self.gap

    @property
    def world_from_board(self) -> np.ndarray:
        """The board frame in the world (4x4): z into the table, centred at `centre`."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x_axis, y_axis = np.array([-s, c, 0.0]), np.array([c, s, 0.0])
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = x_axis, y_axis, np.cross(x_axis, y_axis)
        w, h = self.extent
        pose[:3, 3] = np.array([*self.centre, 0.0]) - (w / 2) * x_axis - (h / 2) * y_axis
        return pose

    def object_points(self) -> np.ndarray:
        """Every marker corner (N*4, 3) in the board frame [m], in the board's order."""
        return np.concatenate([np.asarray(p, dtype=float).reshape(4, 3) for p in self._board.getObjPoints()])

    def world_points(self) -> np.ndarray:
        """Every marker corner (N*4, 3) in the world [m]."""
        pose = self.world_from_board
        return self.object_points() @ pose[:3, :3].T + pose[:3, 3]

    def markers(self) -> tuple[Marker, ...]:
        """The board's squares as work-cell markers (painted by the renderer), no quiet zone of their own
        beyond the gap between them."""
        corners = self.world_points().reshape(-1, 4, 3)
        return tuple(Marker(marker_id, (float(c[:, 0].mean()), float(c[:, 1].mean())), self.side, self.yaw,
                            margin=self.gap / 2)
                     for marker_id, c in zip(self.ids, corners, strict=True))

    def detect_pose(self, image: np.ndarray, matrix: np.ndarray, dist: np.ndarray) -> BoardPose:
        """The board's pose in the camera frame from one image (intrinsics `matrix`, `dist`); `BoardNotSeen`
        when fewer than `MIN_MARKERS` of its markers are found."""
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        detector = cv2.aruco.ArucoDetector(self._board.getDictionary(), params)
        corners, ids, _rejected = detector.detectMarkers(grey)
        mine = [] if ids is None else [int(i) for i in ids.ravel() if int(i) in self.ids]
        if len(mine) < MIN_MARKERS:
            raise BoardNotSeen(f"{len(mine)} of the board's {len(self.ids)} markers (ids {self.ids[0]}-"
                               f"{self.ids[-1]}) in view, at least {MIN_MARKERS} needed")
        obj, img = self._board.matchImagePoints(corners, ids)
        ok, rvec, tvec = cv2.solvePnP(obj, img, matrix, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise BoardNotSeen("solvePnP found no board pose")
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, matrix, dist, rvec, tvec)
        projected, _ = cv2.projectPoints(obj, rvec, tvec, matrix, dist)
        rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
        pose = np.eye(4)
        pose[:3, :3] = cv2.Rodrigues(rvec)[0]
        pose[:3, 3] = tvec.ravel()
        return BoardPose(pose, tuple(sorted(mine)), rms)
