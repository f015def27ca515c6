"""`hil calibrate hand-eye`: the gripper camera's mount on the tool, from views of a board on the table.

Exit codes: 0 written, 1 refused or failed (too few usable views, a residual too high, a camera tilted
on the tool, a device fault), 2 bad input (a bench file, a camera that cannot be opened, a board never
seen), 130 interrupted (the arm stopped).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil calibrate hand-eye`."""
    from hil.cli.calibrate import add_arm_procedure_arguments

    parser = sub.add_parser("hand-eye", help="the gripper camera's mount on the tool (cv2.calibrateHandEye): the "
                                             "arm views a board on the table from safe poses at reduced speed")
    add_arm_procedure_arguments(parser)
    parser.add_argument("--views", type=int, metavar="N", help="visit at most N of the safe views (default: all)")
    parser.add_argument("--board-at", type=float, nargs=2, metavar=("X", "Y"),
                        help="where the board's centre lies on the table [m] (default: 0.10 m nearer the base than "
                             "[arm] ready, 0.20 0.0 on the built-in 5-DOF benches)")
    parser.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Calibrate, print the result, write it; the exit code."""
    from drivers.errors import BenchFault
    from hil.calibration.bench_file import GRIPPER_TABLE, confirm, write_values
    from hil.calibration.hand_eye import MIN_VIEWS, HandEyeError
    from hil.calibration.hand_eye_run import default_board_centre, judge, run_hand_eye
    from hil.calibration.session import PoseRefused
    from hil.calibration.table_board import TableBoard
    from hil.cli.calibrate import arm_procedure
    from hil.run.cameras import twin_gripper_mount
    from hil.run.config_files import BenchConfigError

    if args.views is not None and args.views < MIN_VIEWS:
        raise BenchConfigError(f"--views must be at least {MIN_VIEWS}, got {args.views}")
    setup = arm_procedure(args, "hand-eye")
    bench, twin, controller, z_move = setup.bench, setup.twin, setup.controller, setup.z_move
    target, recording = setup.target, setup.recording
    centre = (args.board_at[0], args.board_at[1]) if args.board_at else default_board_centre(bench)
    board = TableBoard(centre=centre)
    w, h = board.extent
    confirm([f"hand-eye: clear the table and lay the board flat on it, centred at ({board.centre[0]:.3f}, "
             f"{board.centre[1]:.3f}) m, rows along the arm's y axis: a {board.size[0]}x{board.size[1]} grid of "
             f"DICT_4X4_50 markers, ids {board.ids[0]}-{board.ids[-1]}, {board.side * 1e3:.0f} mm with "
             f"{board.gap * 1e3:.0f} mm gaps ({w * 1e3:.0f} x {h * 1e3:.0f} mm).",
             f"hand-eye: the arm then moves by itself through safe views above it at {args.speed:.0%} of each "
             "joint's max velocity; keep clear of it."], args.yes or bench.emulated)
    try:
        result = run_hand_eye(bench, recording, travel_height=z_move, twin=twin, board=board, views=args.views,
                              speed=args.speed, say=lambda line: print(line, file=sys.stderr))
        for s in result.solutions:
            print(f"method {s.method}: board scatter {s.scatter_m * 1e3:.3f} mm, {math.degrees(s.scatter_rad):.3f} deg"
                  f"{'  <- chosen' if s is result.best else ''}")
        m = result.mount
        print(f"mount_above = {m.above:.5f} m, mount_behind = {m.behind:.5f} m (sideways {m.sideways * 1e3:+.2f} mm)")
        print(f"rotation vs the assumed straight-down mount: tilt {math.degrees(m.tilt):.3f} deg, "
              f"twist {math.degrees(m.twist):+.3f} deg")
        print(f"residual: {result.best.scatter_m * 1e3:.3f} mm, {math.degrees(result.best.scatter_rad):.3f} deg over "
              f"{result.views} views ({len(result.skipped)} skipped), controller {controller} at Z_move {z_move:.3f} m")
        if twin is not None:
            true = twin_gripper_mount(twin, z_move)
            tilt = math.degrees(math.hypot(*true.tilt))
            print(f"twin truth: mount_above = {true.above:.5f} m, mount_behind = {true.behind:.5f} m, tilt "
                  f"{tilt:.3f} deg: error {abs(m.above - true.above) * 1e3:.2f} mm above, "
                  f"{abs(m.behind - true.behind) * 1e3:.2f} mm behind, {abs(math.degrees(m.tilt) - tilt):.3f} deg tilt")
        judge(result)
    except (HandEyeError, PoseRefused) as exc:
        print(f"hil calibrate hand-eye: refused: {exc}", file=sys.stderr)
        return 1
    except BenchFault as exc:
        print(f"hil calibrate hand-eye: stopped: {exc.device}: {exc.cause}", file=sys.stderr)
        return 1
    write_values(bench.path, target, {GRIPPER_TABLE: {
        "mount_above": round(m.above, 5), "mount_behind": round(m.behind, 5),
        "mount_residual_mm": round(result.best.scatter_m * 1e3, 3),
        "mount_residual_deg": round(math.degrees(result.best.scatter_rad), 3)}})
    print(f"written: {target} [{GRIPPER_TABLE}] mount_above, mount_behind, mount_residual_mm, mount_residual_deg "
          f"(recording {recording})")
    return 0
