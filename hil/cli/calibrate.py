"""`hil calibrate`: the bench's calibration procedures, one sub-command module each (camera, hand-eye,
reference-pixel), each writing its result into the bench file."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any

#: the procedures' modules, in the order `hil calibrate --help` lists them
PROCEDURES = ("calibrate_camera", "calibrate_hand_eye", "calibrate_reference_pixel", "calibrate_board")


def add_parser(sub: Any) -> None:
    """Register `hil calibrate` and its procedures."""
    calibrate = sub.add_parser("calibrate", help="calibrate a bench with the bench itself: camera intrinsics, "
                                                 "the gripper camera's mount (hand-eye), the reference pixel")
    procedures = calibrate.add_subparsers(dest="procedure", metavar="PROCEDURE", required=True,
                                          parser_class=type(calibrate))
    for name in PROCEDURES:
        import_module(f"hil.cli.{name}").add_parser(procedures)


def add_arm_procedure_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of every procedure that moves the arm: the bench, where to write, the twin, the operator, the
    speed."""
    parser.add_argument("--bench", type=Path, required=True, metavar="BENCH", help="the bench file to calibrate")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, metavar="PATH",
                       help="write the calibrated bench file here (default: <bench stem>.calibrated.toml next to it)")
    where.add_argument("--write", action="store_true", help="write the result into the bench file itself")
    parser.add_argument("--twin", type=Path, metavar="TRUTH.toml",
                        help="emulated bench only: rehearse against a twin built from this bench file (its arm, "
                             "cameras and mount are the truth the result is compared with)")
    parser.add_argument("--controller", metavar="NAME",
                        help="the controller whose travel height Z_move the bench runs at (default: the built-in "
                             "scenario's)")
    parser.add_argument("--recording", type=Path, metavar="RUN.mcap",
                        help="record the calibration's motion and images here (default: next to the output)")
    parser.add_argument("--yes", action="store_true", help="do not wait for Enter before the arm moves")
    parser.add_argument("--speed", type=float, default=0.25, metavar="F",
                        help="the fraction of each joint's max_velocity the arm moves at (0.25)")


@dataclass(frozen=True)
class ArmProcedure:
    """What an arm-moving procedure's options resolve to: the bench, its twin (an in-process rehearsal), the
    controller and its travel height Z_move [m], the bench file written and the recording of the motion."""

    bench: Any
    twin: Any
    controller: str
    z_move: float
    target: Path
    recording: Path


def arm_procedure(args: argparse.Namespace, procedure: str) -> ArmProcedure:
    """Check and resolve the shared options of `procedure` (its name names the default recording); a bad one
    is a `BenchConfigError` (one line, exit 2)."""
    from hil.calibration.bench_file import load_twin, output_path, travel_height
    from hil.run.config import load_bench
    from hil.run.config_files import BenchConfigError

    if not 0.01 <= args.speed <= 1.0:
        raise BenchConfigError(f"--speed must be in [0.01, 1], got {args.speed}")
    bench = load_bench(args.bench)
    twin = load_twin(bench, args.twin)
    controller, z_move = travel_height(args.controller)
    target = output_path(bench.path, args.out, args.write)
    recording = args.recording or target.with_name(f"{target.stem}.{procedure}.mcap")
    if not recording.parent.is_dir():
        raise BenchConfigError(f"--recording {recording}: no such directory {recording.parent}")
    return ArmProcedure(bench, twin, controller, z_move, target, recording)
