"""`hil calibrate reference-pixel`: where an object centred between the open jaws appears in the gripper
camera at the travel height Z_move (Table V's X_ref), written as `reference_pixel = [u, v]`.

Exit codes: 0 written, 1 failed (a device fault, a pose refused), 2 bad input (a bench file, a camera
that cannot be opened, no object seen under the jaws), 130 interrupted (the arm stopped).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil calibrate reference-pixel`."""
    from hil.cli.calibrate import add_arm_procedure_arguments

    parser = sub.add_parser("reference-pixel", help="the reference pixel X_ref: where an object centred between "
                                                    "the open jaws appears in the gripper camera at Z_move")
    add_arm_procedure_arguments(parser)
    parser.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Find the reference pixel, print it, write it; the exit code."""
    from control.vision.classifier import ModelError
    from drivers.errors import BenchFault
    from hil.calibration.bench_file import GRIPPER_TABLE, confirm, write_values
    from hil.calibration.reference_pixel import run_reference_pixel
    from hil.calibration.session import PoseRefused
    from hil.cli.calibrate import arm_procedure

    setup = arm_procedure(args, "reference-pixel")
    bench, twin, controller, z_move = setup.bench, setup.twin, setup.controller, setup.z_move
    target, recording = setup.target, setup.recording
    ready = bench.arm.ready
    skip = args.yes or bench.emulated
    confirm([f"reference-pixel: the arm moves to ({ready.x:.3f}, {ready.y:.3f}) m at Z_move {z_move:.3f} m at "
             f"{args.speed:.0%} of each joint's max velocity and opens its jaws; keep clear of it."], skip)

    def in_place() -> None:
        confirm(["reference-pixel: centre an object on the table between the open jaws (below the tool point), "
                 "nothing else in view."], skip)

    try:
        found = run_reference_pixel(bench, recording, controller=controller, twin=twin, in_place=in_place,
                                    speed=args.speed)
    except ModelError as exc:
        print(f"hil calibrate reference-pixel: {exc}", file=sys.stderr)
        return 2
    except PoseRefused as exc:
        print(f"hil calibrate reference-pixel: refused: {exc}", file=sys.stderr)
        return 1
    except BenchFault as exc:
        print(f"hil calibrate reference-pixel: stopped: {exc.device}: {exc.cause}", file=sys.stderr)
        return 1
    u, v = found.pixel
    print(f"reference_pixel = [{u:.2f}, {v:.2f}] px ({found.label}, spread {found.spread_px:.2f} px over the frames; "
          f"was [{bench.reference_pixel[0]:.2f}, {bench.reference_pixel[1]:.2f}]), controller {controller} at "
          f"Z_move {z_move:.3f} m")
    if found.truth is not None:
        print(f"twin truth: [{found.truth[0]:.2f}, {found.truth[1]:.2f}] px, error {found.error_px:.2f} px")
    write_values(bench.path, target, {GRIPPER_TABLE: {"reference_pixel": [round(u, 2), round(v, 2)]}})
    print(f"written: {target} [{GRIPPER_TABLE}] reference_pixel (recording {recording})")
    return 0
