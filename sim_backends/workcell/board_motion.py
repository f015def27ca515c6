"""A person moving a calibration board through a camera's view: a seeded, scripted sequence of board poses.

The script is a list of key poses (the board's centre on a chosen pixel at a chosen distance, tilted
about its own x and y axes, turned in its plane) and the board glides between them, as a hand moves
it: position linearly, orientation along the shortest rotation, eased in and out, `move_s` seconds
from one key pose to the next. `pose_at(t)` is the pose at time t [s]; a looping motion starts over
at the end (the twin's camera stream), a single one stays at its last pose.

`sweep` is the motion a careful person makes: the centre, the four corners and the four edges of the
image, near and far, each key pose tilted 25-40 deg about one or both board axes. `flat` visits the
same places but holds the board parallel to the image (a calibration cannot find the focal length
from it), `corner` keeps the board in the image's top-left corner: the two bad rehearsals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim_backends.pinhole import PinholeCamera

MOTIONS = ("sweep", "flat", "corner")


@dataclass(frozen=True)
class BoardMotion:
    """Key poses (camera_from_board, 4x4 each) and the time between two of them [s]."""

    keys: tuple[np.ndarray, ...]
    move_s: float = 0.6
    loop: bool = False

    @property
    def duration(self) -> float:
        """Seconds from the first key pose to the last (one pass)."""
        return self.move_s * (len(self.keys) - 1)

    def pose_at(self, t: float) -> np.ndarray:
        """The board's pose at `t` seconds from the start."""
        if len(self.keys) == 1:
            return self.keys[0].copy()
        if self.loop:
            t = t % (self.move_s * len(self.keys))  # the last key glides back to the first
        pos = max(t, 0.0) / self.move_s
        i = math.floor(pos)
        if not self.loop and i >= len(self.keys) - 1:
            return self.keys[-1].copy()
        a, b = self.keys[i % len(self.keys)], self.keys[(i + 1) % len(self.keys)]
        f = pos - i
        f = f * f * (3.0 - 2.0 * f)  # a hand eases in and out of each move
        turn, _ = cv2.Rodrigues(a[:3, :3].T @ b[:3, :3])
        rotation, _ = cv2.Rodrigues(turn * f)
        pose = np.eye(4)
        pose[:3, :3] = a[:3, :3] @ rotation
        pose[:3, 3] = (1.0 - f) * a[:3, 3] + f * b[:3, 3]
        return pose

    def frames(self, fps: float) -> list[np.ndarray]:
        """The poses a camera at `fps` sees during one pass."""
        n = math.floor(self.duration * fps) + 1
        return [self.pose_at(k / fps) for k in range(n)]


def _rotation(tilt_x: float, tilt_y: float, roll: float) -> np.ndarray:
    """The board's orientation in the camera: turned `roll` in the image plane, then tilted about its own x
    and y axes [rad]."""
    rz, _ = cv2.Rodrigues(np.array([0.0, 0.0, roll]))
    rx, _ = cv2.Rodrigues(np.array([tilt_x, 0.0, 0.0]))
    ry, _ = cv2.Rodrigues(np.array([0.0, tilt_y, 0.0]))
    return rz @ rx @ ry


def board_pose(camera: PinholeCamera, board_size: tuple[float, float], target_px: tuple[float, float],
               fill: float, tilt_x: float = 0.0, tilt_y: float = 0.0, roll: float = 0.0,
               margin_px: float = 8.0) -> np.ndarray:
    """The pose that puts the board's centre near `target_px`, `fill` of the image width wide, at the given tilts
    and roll [rad], moved toward the image centre as far as needed for the whole board to stay in view."""
    w, h = board_size
    depth = camera.fx * w / (fill * camera.width)
    rotation = _rotation(tilt_x, tilt_y, roll)
    centre_px = np.array([camera.cx, camera.cy])
    target = np.array(target_px, dtype=float)
    outline = np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0],
                        [w / 2, 0.0, 0.0], [w, h / 2, 0.0], [w / 2, h, 0.0], [0.0, h / 2, 0.0]])
    pose = np.eye(4)
    pose[:3, :3] = rotation
    lo, hi = np.array([margin_px, margin_px]), np.array([camera.width - margin_px, camera.height - margin_px])
    for _ in range(40):  # too large to fit anywhere: a little farther away, and again from the target
        target = np.array(target_px, dtype=float)
        for _ in range(150):
            ray = np.array([(target[0] - camera.cx) / camera.fx, (target[1] - camera.cy) / camera.fy, 1.0])
            pose[:3, 3] = depth * ray - rotation @ np.array([w / 2, h / 2, 0.0])
            px = camera.project_points(np.eye(4), outline @ rotation.T + pose[:3, 3])
            if np.isfinite(px).all() and (px >= lo).all() and (px <= hi).all():
                return pose
            target = target + 0.02 * (centre_px - target)
        depth *= 1.05
    return pose


def scripted_motion(camera: PinholeCamera, board_size: tuple[float, float], kind: str = "sweep", *,
                    seed: int = 0, move_s: float = 0.6, loop: bool = False) -> BoardMotion:
    """The seeded motion `kind` (one of MOTIONS) of a board of `board_size` (width, height) [m] before `camera`."""
    if kind not in MOTIONS:
        raise ValueError(f"unknown board motion {kind!r}; expected one of {', '.join(MOTIONS)}")
    rng = np.random.default_rng(seed)
    W, H = camera.width, camera.height
    places = [(0.5, 0.5), (0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (1.0, 1.0), (0.5, 1.0), (0.0, 1.0),
              (0.0, 0.5)]
    if kind == "corner":
        places = [(0.0, 0.0), (0.1, 0.05), (0.05, 0.1)]
    tilts = [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)]
    keys: list[np.ndarray] = []
    k = 0
    for fill in (0.5, 0.33):
        for fx_, fy_ in places:
            sx, sy = tilts[k % len(tilts)]
            k += 1
            angle = math.radians(float(rng.uniform(25.0, 40.0)))
            tilt_x, tilt_y = (0.0, 0.0) if kind == "flat" else (sx * angle, sy * angle)
            roll = math.radians(float(rng.uniform(-15.0, 15.0)))
            target = (fx_ * (W - 1), fy_ * (H - 1))
            keys.append(board_pose(camera, board_size, target, fill, tilt_x, tilt_y, roll))
    return BoardMotion(tuple(keys), move_s, loop)
