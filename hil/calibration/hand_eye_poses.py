"""The hand-eye calibration's views: safe joint poses above the board, every one checked before a move.

Hand-eye needs the tool turned about at least two non-parallel axes between views. The arm's IK
keeps the tool pointing down, so each view is a tool-down pose (IK) at a height and a yaw (turns
about the vertical) with its wrist's pitch joint (the next-to-last joint) bent by a tilt (turns
about a horizontal axis) and aimed: the tool-down pose's x, y are solved (Newton on the predicted
image of the board's centre) so that the nominal camera mount sees the board's centre mid-image.
A candidate is kept only when it is reachable (IK, every joint inside its limits with a margin),
every joint frame, the tool point and the camera stay `clearance` above the table, also along the
joint-space path from the previous view, and the nominal camera sees the whole board. The rest are
reported with the reason, and never commanded.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from control.kinematics import ToolPose, forward, link_frames
from hil.calibration.table_board import TableBoard
from hil.run.arm_model import ArmModel
from sim_backends.pinhole import GripperCameraMount, PinholeCamera

#: the candidate views: tool heights above the table [m], yaws [rad], wrist tilts [rad]
HEIGHTS = (0.18, 0.24)
YAWS = (-0.5, 0.0, 0.5)
TILTS = (-0.45, -0.25, 0.0, 0.25)
#: how far inside its limits [rad] every joint of a view must be
LIMIT_MARGIN = 0.02
#: the least height [m] above the table of every joint frame, the tool point and the camera
MIN_CLEARANCE = 0.05
#: how far inside the image [px] every board corner must be predicted
VIEW_MARGIN_PX = 15.0
#: the steepest view of the board [rad] (angle between the optical axis and the board's normal)
MAX_VIEW_ANGLE = math.radians(40.0)
#: joint-space samples checked along each path between views
PATH_SAMPLES = 24


@dataclass(frozen=True)
class Candidate:
    """A view's name (height, yaw, tilt) and its joint angles [rad] (None: unreachable)."""

    name: str
    q: np.ndarray | None
    reason: str = ""


@dataclass
class ViewPlan:
    """The views to visit in order (name, joints [rad]) and the candidates refused, each with its reason."""

    views: list[tuple[str, np.ndarray]] = field(default_factory=list)
    refused: list[tuple[str, str]] = field(default_factory=list)


@dataclass(frozen=True)
class SafetyChecks:
    """What a commanded pose must satisfy: joint limits [rad] (with a margin), clearance above the table [m]."""

    lower: np.ndarray
    upper: np.ndarray
    clearance: float
    margin: float = LIMIT_MARGIN

    def problem(self, arm: ArmModel, mount: GripperCameraMount, q: np.ndarray) -> str:
        """Why joints `q` may not be commanded ("" when they may)."""
        low, high = self.lower + self.margin, self.upper - self.margin
        for i, name in enumerate(arm.joint_names):
            if not low[i] <= q[i] <= high[i]:
                return (f"joint {name} at {math.degrees(q[i]):.1f} deg is outside its limits "
                        f"[{math.degrees(self.lower[i]):.1f}, {math.degrees(self.upper[i]):.1f}] deg "
                        f"less {math.degrees(self.margin):.1f} deg")
        frames = link_frames(arm.dh, q)
        camera = mount.camera_pose(frames[-1])
        heights = [("joint frame " + str(i), float(f[2, 3])) for i, f in enumerate(frames[1:-1], 1)]
        heights += [("tool point", float(frames[-1][2, 3])), ("camera", float(camera[2, 3]))]
        for what, z in heights:
            if z < self.clearance:
                return f"the {what} would be {z * 1e3:.0f} mm above the table (at least {self.clearance * 1e3:.0f} mm)"
        return ""

    def path_problem(self, arm: ArmModel, mount: GripperCameraMount, start: np.ndarray, goal: np.ndarray) -> str:
        """Why the joint-space path `start` -> `goal` may not be commanded ("" when it may)."""
        for s in np.linspace(0.0, 1.0, PATH_SAMPLES):
            problem = self.problem(arm, mount, start + s * (goal - start))
            if problem:
                return f"on the way there {problem}"
        return ""


def board_problem(board: TableBoard, camera: PinholeCamera, camera_pose: np.ndarray) -> str:
    """Why the camera at `camera_pose` would not see the whole board ("" when it would)."""
    normal_up = -board.world_from_board[:3, 2]
    angle = math.acos(max(-1.0, min(1.0, float(-camera_pose[:3, 2] @ normal_up))))
    if angle > MAX_VIEW_ANGLE:
        return f"the board would be seen at {math.degrees(angle):.0f} deg (at most {math.degrees(MAX_VIEW_ANGLE):.0f})"
    px = camera.project_points(camera_pose, board.world_points())
    m = VIEW_MARGIN_PX
    inside = np.isfinite(px).all(axis=1) & (px[:, 0] >= m) & (px[:, 0] < camera.width - m) & \
        (px[:, 1] >= m) & (px[:, 1] < camera.height - m)
    if not inside.all():
        return f"{int((~inside).sum())} of the board's {len(px)} corners would be out of view"
    return ""


def _wrist(q: np.ndarray, tilt: float) -> np.ndarray:
    """`q` with the wrist's pitch joint (the next-to-last) bent by `tilt` [rad]."""
    out = q.copy()
    out[-2] += tilt
    return out


def _aim(arm: ArmModel, mount: GripperCameraMount, camera: PinholeCamera, target: np.ndarray, z: float, yaw: float,
         tilt: float, near: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Joints of the tool-down pose at height `z`, `yaw`, its wrist bent by `tilt`, whose x, y put the world
    point `target` mid-image in the nominal camera (Newton on x, y, numerical Jacobian); None and why if none."""
    centre = np.array([camera.cx, camera.cy])
    c, s = math.cos(yaw), math.sin(yaw)
    xy = np.asarray(target[:2], dtype=float) + mount.behind * np.array([c, s])  # the untilted camera above target

    def pixel(p: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, str]:
        ik = arm.solve(ToolPose(float(p[0]), float(p[1]), z, yaw), near)
        if not ik.ok or ik.q is None:
            return None, None, ik.reason
        q = _wrist(ik.q, tilt)
        px = camera.project_points(mount.camera_pose(forward(arm.dh, q)), target)[0]
        if not np.isfinite(px).all():
            return None, None, "the board would be behind the camera"
        return q, px, ""

    h = 1e-4
    for _ in range(8):
        q, px, why = pixel(xy)
        if q is None or px is None:
            return None, why
        error = px - centre
        if float(np.hypot(*error)) < 0.5:
            return q, ""
        jac = np.empty((2, 2))
        for k in range(2):
            step = np.zeros(2)
            step[k] = h
            _q, p2, why = pixel(xy + step)
            if p2 is None:
                return None, why
            jac[:, k] = (p2 - px) / h
        try:
            xy = xy - np.clip(np.linalg.solve(jac, error), -0.05, 0.05)
        except np.linalg.LinAlgError:
            return None, "the board's image does not follow the tool (singular pose)"
    q, px, why = pixel(xy)
    return (q, "") if q is not None else (None, why)


def candidates(arm: ArmModel, mount: GripperCameraMount, camera: PinholeCamera, board: TableBoard,
               near: np.ndarray, heights: Sequence[float] = HEIGHTS, yaws: Sequence[float] = YAWS,
               tilts: Sequence[float] = TILTS) -> list[Candidate]:
    """Every candidate view over heights x yaws x tilts, aimed at the board's centre (joints, or why not)."""
    target = np.array([*board.centre, 0.0])
    out = []
    for z, yaw, tilt in itertools.product(heights, yaws, tilts):
        name = f"z {z * 1e3:.0f} mm, yaw {math.degrees(yaw):+.0f} deg, tilt {math.degrees(tilt):+.0f} deg"
        q, why = _aim(arm, mount, camera, target, z, yaw, tilt, near)
        out.append(Candidate(name, q, why))
    return out


def plan_views(arm: ArmModel, mount: GripperCameraMount, camera: PinholeCamera, board: TableBoard,
               checks: SafetyChecks, start: np.ndarray, pool: Sequence[Candidate],
               count: int | None = None) -> ViewPlan:
    """The views of `pool` that pass every check (at most `count`, spread evenly over the pool's order; None:
    all), in visiting order from joints `start` (each next view the nearest in joint space whose path there is
    safe); the refused ones with their reasons."""
    plan = ViewPlan()
    usable: list[tuple[str, np.ndarray]] = []
    for c in pool:
        if c.q is None:
            plan.refused.append((c.name, c.reason))
            continue
        why = checks.problem(arm, mount, c.q) or board_problem(board, camera, mount.camera_pose(forward(arm.dh, c.q)))
        if why:
            plan.refused.append((c.name, why))
        else:
            usable.append((c.name, c.q))
    if count is not None and count < len(usable):
        keep = set(np.linspace(0, len(usable) - 1, count).round().astype(int).tolist())
        plan.refused += [(name, f"not needed (at most {count} views)") for i, (name, _q) in enumerate(usable)
                         if i not in keep]
        usable = [v for i, v in enumerate(usable) if i in keep]
    here = np.asarray(start, dtype=float)
    while usable:
        usable.sort(key=lambda v: float(np.max(np.abs(v[1] - here))))
        for i, (name, q) in enumerate(usable):
            why = checks.path_problem(arm, mount, here, q)
            if not why:
                plan.views.append((name, q))
                here = q
                usable.pop(i)
                break
        else:
            plan.refused += [(name, "no safe joint-space path there from the views before it") for name, _q in usable]
            break
    return plan
