"""The hand-eye procedure on a bench: plan safe views of the board, visit them, solve, judge, report.

The arm moves (hil/calibration/session.py) from its ready pose through the planned views
(hil/calibration/hand_eye_poses.py), the gripper camera finds the board at each (the configured
intrinsics and distortion), the tool pose comes from the forward kinematics of the measured joints
once the arm has settled, and `cv2.calibrateHandEye`'s methods are compared (hil/calibration/hand_eye.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.kinematics import forward
from hil.calibration.hand_eye import (
    MIN_VIEWS,
    HandEyeError,
    Mount,
    Solution,
    View,
    check_mount,
    check_solution,
    mount_of,
    solve,
)
from hil.calibration.hand_eye_poses import SafetyChecks, ViewPlan, candidates, plan_views
from hil.calibration.session import SPEED_FRACTION, open_calibration_bench
from hil.calibration.table_board import BoardNotSeen, TableBoard
from hil.run.cameras import DEFAULT_OBJECT_TOP, gripper_mount, pinhole_model
from hil.run.config import BenchConfig
from hil.run.config_files import BenchConfigError
from sim_backends.workcell import WorkCell
from sim_backends.workcell.layout import DEFAULT_MARKERS

#: how much nearer the base [m] than the ready pose the board lies by default (every view then in reach)
BOARD_BEFORE_READY = 0.10
#: the built-in 5-DOF arms' board centre [m] (their ready pose is 0.30 m out)
BOARD_CENTRE = (0.20, 0.0)


def default_board_centre(bench: BenchConfig) -> tuple[float, float]:
    """Where the board lies unless told [m]: `BOARD_BEFORE_READY` nearer the base than the ready pose."""
    ready = bench.arm.ready
    reach = math.hypot(ready.x, ready.y)
    if reach <= BOARD_BEFORE_READY:
        return (ready.x, ready.y)
    scale = (reach - BOARD_BEFORE_READY) / reach
    return (round(ready.x * scale, 4), round(ready.y * scale, 4))


class BoardNeverSeen(BenchConfigError):
    """No view showed the board: it is not on the table where the procedure expects it (bad input)."""


@dataclass
class HandEyeResult:
    """What the procedure found: the chosen solution, every method's, the mount, the views used and skipped."""

    best: Solution
    solutions: list[Solution]
    mount: Mount
    views: int
    skipped: list[tuple[str, str]] = field(default_factory=list)
    refused: list[tuple[str, str]] = field(default_factory=list)
    commanded_min_z: float = math.nan
    """The lowest tool point [m] any command of the run asked for."""


def calibration_cell(board: TableBoard) -> WorkCell:
    """The twin's table for the hand-eye calibration: the table markers and the board, nothing else."""
    return WorkCell(markers=(*DEFAULT_MARKERS, *board.markers()))


def hand_eye_cell(bench: BenchConfig) -> WorkCell:
    """The twin's table for `bench`'s hand-eye calibration: the board at its default place."""
    return calibration_cell(TableBoard(centre=default_board_centre(bench)))


def plan_for(bench: BenchConfig, board: TableBoard, travel_height: float, start: np.ndarray,
             checks: SafetyChecks, count: int | None) -> ViewPlan:
    """The views of `board` the bench may visit from `start` (at most `count`: every usable one for None)."""
    mount = gripper_mount(bench, travel_height, DEFAULT_OBJECT_TOP)
    camera = pinhole_model(bench.gripper)
    pool = candidates(bench.arm, mount, camera, board, start)
    return plan_views(bench.arm, mount, camera, board, checks, start, pool, count)


def run_hand_eye(bench: BenchConfig, recording: Path, *, travel_height: float, twin: BenchConfig | None = None,
                 board: TableBoard | None = None, twin_board: TableBoard | None = None, views: int | None = None,
                 speed: float = SPEED_FRACTION, say: Callable[[str], None] = print) -> HandEyeResult:
    """Calibrate the gripper camera's mount on `bench` (the board expected at `board`; on a twin it lies at
    `twin_board`, default the same). Raises `HandEyeError` when refused, `BoardNeverSeen` when no view
    shows the board, `BenchConfigError` on bad input, a `BenchFault` when a device fails."""
    board = board or TableBoard(centre=default_board_centre(bench))
    cell = calibration_cell(twin_board or board)
    matrix, dist = bench.gripper.matrix, bench.gripper.dist_coeffs
    found: list[View] = []
    skipped: list[tuple[str, str]] = []
    with open_calibration_bench(bench, cell, recording, "hand-eye", travel_height=travel_height, twin=twin,
                                speed=speed) as cal:
        cal.move_to(bench.arm.ready)
        start = cal.joints  # planning and detecting while the arm holds (on the wall clock, every period commanded)
        plan = cal.loop.hold_while(lambda: plan_for(bench, board, travel_height, start, cal.checks, views))
        if len(plan.views) < MIN_VIEWS:
            reasons = "; ".join(f"{n}: {r}" for n, r in plan.refused[:3])
            raise HandEyeError(f"{len(plan.views)} safe views of the board at ({board.centre[0]:.3f}, "
                               f"{board.centre[1]:.3f}) m, at least {MIN_VIEWS} needed ({reasons})")
        for name, why in plan.refused:
            say(f"hand-eye: candidate view {name} left out: {why}")
        say(f"hand-eye: {len(plan.views)} views planned ({len(plan.refused)} candidates left out), "
            f"moving at {speed:.0%} of each joint's max velocity")
        for i, (name, q) in enumerate(plan.views, 1):
            cal.move(q)
            frame = cal.frames(1)[0]
            tool = forward(bench.arm.dh, cal.joints)  # the measured joints, settled
            try:
                pose = cal.loop.hold_while(lambda image=frame.image: board.detect_pose(image, matrix, dist))
            except BoardNotSeen as exc:
                skipped.append((name, str(exc)))
                say(f"hand-eye: view {i}/{len(plan.views)} ({name}): skipped, {exc}")
                continue
            found.append(View(tool, pose.camera_from_board))
            say(f"hand-eye: view {i}/{len(plan.views)} ({name}): {len(pose.marker_ids)} markers, "
                f"rms {pose.rms_px:.2f} px")
        cal.move_to(bench.arm.ready)
        lowest = cal.commanded_min_z
    if not found:
        raise BoardNeverSeen(f"the gripper camera never saw the board in {len(plan.views)} views (a 4x3 grid of "
                             f"DICT_4X4_50 markers, ids {board.ids[0]}-{board.ids[-1]}, expected flat on the "
                             f"table centred at ({board.centre[0]:.3f}, {board.centre[1]:.3f}) m)")
    solutions = solve(found, board.object_points()) if len(found) >= 3 else []
    if not solutions:
        raise HandEyeError(f"{len(found)} usable views, at least {MIN_VIEWS} needed")
    best = solutions[0]
    check_solution(best, found)
    result = HandEyeResult(best, solutions, mount_of(best.tool_from_camera), len(found), skipped, plan.refused,
                           lowest)
    return result


def judge(result: HandEyeResult) -> None:
    """Refuse (`HandEyeError`) a mount the bench's model cannot stand for."""
    check_mount(result.mount)
