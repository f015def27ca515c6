"""Hand-eye calibration of the gripper camera: its pose on the tool from views of a board on the table.

Each view pairs the tool's pose in the base frame (forward kinematics of the measured joints) with
the board's pose in the camera (hil/calibration/table_board.py). `cv2.calibrateHandEye` solves the
camera-on-tool transform X by each of OpenCV's methods (Tsai, Park, Horaud, Andreff, Daniilidis);
the most consistent one is chosen: with the right X the board, which never moves, lands at the same
place in the base frame from every view (base_from_tool @ X @ camera_from_board), so the method
whose board corners scatter least over the views wins. That scatter is the residual.

`mount_of` turns X into the bench's mount model (sim_backends/pinhole.py: the camera looking
straight down the tool axis, `above` and `behind` the tool point), and refuses a camera tilted or
offset sideways on the tool beyond what that model can stand for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from sim_backends.pinhole import GripperCameraMount

#: the camera's axes in the tool frame as the bench assumes them (looking straight down the tool axis)
NOMINAL_ROTATION = GripperCameraMount(behind=0.0, above=0.0).camera_pose(np.eye(4))[:3, :3]

#: OpenCV's hand-eye methods, compared on every calibration
METHODS: dict[str, int] = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
    "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
#: fewest usable views a calibration accepts
MIN_VIEWS = 6
#: the largest board scatter [m] and rotation scatter [rad] over the views a calibration accepts
MAX_RESIDUAL_M = 0.002
MAX_RESIDUAL_RAD = math.radians(0.5)
#: the least turn [rad] of the tool between views about a second axis, across the first (hand-eye needs two)
MIN_SECOND_TURN = math.radians(8.0)
#: the largest tilt of the camera's axes from the assumed straight-down mount [rad] and the largest
#: sideways offset [m] the bench's mount model stands for
MAX_TILT_RAD = math.radians(3.0)
MAX_SIDEWAYS_M = 0.005


class HandEyeError(RuntimeError):
    """The calibration is refused: too few views, a residual too high, a mount the bench cannot model."""


@dataclass(frozen=True)
class View:
    """One view: the tool in the base frame and the board in the camera frame (4x4 each)."""

    base_from_tool: np.ndarray
    camera_from_board: np.ndarray


@dataclass(frozen=True)
class Solution:
    """One method's camera-on-tool transform (4x4 tool_from_camera) and its consistency over the views:
    rms scatter of the board's corners [m] and of its rotation [rad] in the base frame."""

    method: str
    tool_from_camera: np.ndarray
    scatter_m: float
    scatter_rad: float

    @property
    def ok(self) -> bool:
        """A finite solution (a degenerate set of views gives NaN)."""
        return bool(np.all(np.isfinite(self.tool_from_camera))) and math.isfinite(self.scatter_m)


@dataclass(frozen=True)
class Mount:
    """The camera mount on the tool in the bench's model, and how far the found one departs from it:
    `above`, `behind` [m] (sim_backends.pinhole.GripperCameraMount), `sideways` [m] (along +y_tool, which
    the model has not), `tilt` (the optical axis from the tool axis) and `twist` (about it) [rad]."""

    above: float
    behind: float
    sideways: float
    tilt: float
    twist: float


def _rotation_angle(rotation: np.ndarray) -> float:
    """The angle [rad] of a rotation matrix."""
    return float(np.linalg.norm(cv2.Rodrigues(np.asarray(rotation, dtype=float))[0]))


def _mean_rotation(rotations: Sequence[np.ndarray]) -> np.ndarray:
    """The chordal mean of rotation matrices (the SVD projection of their sum)."""
    u, _s, vt = np.linalg.svd(np.sum(rotations, axis=0))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def board_scatter(views: Sequence[View], tool_from_camera: np.ndarray,
                  board_points: np.ndarray) -> tuple[float, float]:
    """How far apart the board lands in the base frame over the views with this X: rms distance [m] of
    each board point from its mean position, rms angle [rad] of each view's board rotation from their mean."""
    poses = [v.base_from_tool @ tool_from_camera @ v.camera_from_board for v in views]
    pts = np.stack([board_points @ p[:3, :3].T + p[:3, 3] for p in poses])
    scatter = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=-1))))
    mean = _mean_rotation([p[:3, :3] for p in poses])
    angles = [_rotation_angle(mean.T @ p[:3, :3]) for p in poses]
    return scatter, float(np.sqrt(np.mean(np.square(angles))))


def solve(views: Sequence[View], board_points: np.ndarray) -> list[Solution]:
    """Every method's solution, the most consistent first (smallest board scatter; a failed method last)."""
    if len(views) < 3:
        raise HandEyeError(f"{len(views)} usable views, at least {MIN_VIEWS} needed")
    r_g = [v.base_from_tool[:3, :3] for v in views]
    t_g = [v.base_from_tool[:3, 3].reshape(3, 1) for v in views]
    r_t = [v.camera_from_board[:3, :3] for v in views]
    t_t = [v.camera_from_board[:3, 3].reshape(3, 1) for v in views]
    out = []
    for name, method in METHODS.items():
        x = np.full((4, 4), np.nan)
        try:
            rotation, translation = cv2.calibrateHandEye(r_g, t_g, r_t, t_t, method=method)
            x = np.eye(4)
            x[:3, :3], x[:3, 3] = rotation, np.asarray(translation).ravel()
        except cv2.error:
            pass
        scatter = board_scatter(views, x, board_points) if np.all(np.isfinite(x)) else (math.inf, math.inf)
        out.append(Solution(name, x, *scatter))
    return sorted(out, key=lambda s: (not s.ok, s.scatter_m if math.isfinite(s.scatter_m) else math.inf))


def mount_of(tool_from_camera: np.ndarray) -> Mount:
    """The bench's mount model of a camera-on-tool transform: above and behind the tool point, and the
    parts it cannot model (sideways offset, tilt, twist)."""
    rotation = NOMINAL_ROTATION.T @ tool_from_camera[:3, :3]  # the found camera axes in the assumed camera's
    z = rotation[:, 2]
    tilt = math.acos(max(-1.0, min(1.0, float(z[2]))))
    twist = math.atan2(float(rotation[1, 0] - rotation[0, 1]), float(rotation[0, 0] + rotation[1, 1]))
    x, y, zt = (float(v) for v in tool_from_camera[:3, 3])
    return Mount(above=-zt, behind=-x, sideways=y, tilt=tilt, twist=twist)


def check_mount(mount: Mount) -> None:
    """Refuse (`HandEyeError`) a mount the bench's model (looking along the tool axis) cannot stand for."""
    if mount.tilt > MAX_TILT_RAD or abs(mount.twist) > MAX_TILT_RAD:
        raise HandEyeError(f"the camera is tilted {math.degrees(mount.tilt):.1f} deg and twisted "
                           f"{math.degrees(mount.twist):.1f} deg on the tool (at most {math.degrees(MAX_TILT_RAD):.0f} "
                           "deg each): the bench assumes it looks straight along the tool axis; re-mount it")
    if abs(mount.sideways) > MAX_SIDEWAYS_M:
        raise HandEyeError(f"the camera sits {mount.sideways * 1e3:.1f} mm sideways of the tool axis (at most "
                           f"{MAX_SIDEWAYS_M * 1e3:.0f} mm): the bench's mount model has only above and behind; "
                           "re-mount it")
    if mount.above <= 0:
        raise HandEyeError(f"the camera comes out {-mount.above * 1e3:.1f} mm below the tool point: not a mount "
                           "the bench can use (check the views and the intrinsics)")


def second_turn(views: Sequence[View]) -> float:
    """How far [rad] the views turn the tool about a second axis: the second singular value of their
    rotations from the first view (as rotation vectors). Rotations about one axis only leave the camera's
    offset along it unknown, whatever the board's scatter says."""
    first = views[0].base_from_tool[:3, :3]
    turns = np.array([cv2.Rodrigues(first.T @ v.base_from_tool[:3, :3])[0].ravel() for v in views[1:]])
    if len(turns) < 2:
        return 0.0
    return float(np.linalg.svd(turns, compute_uv=False)[1] / math.sqrt(len(turns)))


def check_solution(best: Solution, views: Sequence[View]) -> None:
    """Refuse (`HandEyeError`) a solution from too few views, views turning about one axis only, or one too
    inconsistent over them."""
    if len(views) < MIN_VIEWS:
        raise HandEyeError(f"{len(views)} usable views, at least {MIN_VIEWS} needed")
    turn = second_turn(views)
    if turn < MIN_SECOND_TURN:
        raise HandEyeError(f"the views turn the tool about one axis only (rms {math.degrees(turn):.1f} deg about a "
                           f"second, at least {math.degrees(MIN_SECOND_TURN):.0f} needed): the mount is not determined")
    if not best.ok:
        raise HandEyeError("no hand-eye method found a solution (are the views' rotations varied enough?)")
    if best.scatter_m > MAX_RESIDUAL_M or best.scatter_rad > MAX_RESIDUAL_RAD:
        raise HandEyeError(f"residual too high: the board scatters {best.scatter_m * 1e3:.2f} mm and "
                           f"{math.degrees(best.scatter_rad):.2f} deg over the views (at most "
                           f"{MAX_RESIDUAL_M * 1e3:.1f} mm, {math.degrees(MAX_RESIDUAL_RAD):.1f} deg)")
