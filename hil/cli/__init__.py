"""The `hil` command: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import NoReturn

from drivers.errors import ConfigError, DriverError
from hil.run.config_files import BenchConfigError


def _version() -> str:
    try:
        return metadata.version("visual-servo-hil")
    except metadata.PackageNotFoundError:
        return "unknown"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `hil: error: ...` and exit code 2, no usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _bounded(kind: type[int] | type[float], accept: Callable[[float], bool], what: str) -> Callable[[str], float]:
    """An argparse type: `kind(text)` if `accept` takes it, else the one line "TEXT is not WHAT"."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"{text} is not {what}")
        return value

    return parse


_probability = _bounded(float, lambda v: 0.0 <= v <= 1.0, "a probability in [0, 1]")
_seed = _bounded(int, lambda v: v >= 0, "a seed (an integer >= 0)")
_fps = _bounded(float, lambda v: 1.0 <= v <= 240.0, "a frame rate in 1-240 fps")
_reply_timeout = _bounded(float, lambda v: 0.0 < v <= 10.0, "a reply timeout in (0, 10] s")
_BAUDRATES = (115_200, 230_400, 460_800, 921_600, 1_000_000, 2_000_000)
#: the baud rates a Dynamixel X-series servo's Baud Rate item selects (e-manual, address 8)
_DYNAMIXEL_BAUDRATES = (9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)


def _servo_ids(text: str) -> tuple[int, ...]:
    """An argparse type: Dynamixel IDs 0-252 as ``1-6``, ``1,3,5`` or both (``1-3,7``), no repeats."""
    ids: list[int] = []
    try:
        for part in text.split(","):
            low, _, high = part.partition("-")
            first, last = int(low), int(high or low)
            if last < first:
                raise ValueError(part)
            ids += range(first, last + 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of servo IDs such as 1-6 or 1,3,5") from None
    if not ids or len(set(ids)) != len(ids) or not all(0 <= i <= 252 for i in ids):
        raise argparse.ArgumentTypeError(f"{text} is not a list of distinct servo IDs 0-252 such as 1-6 or 1,3,5")
    return tuple(ids)


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hil", description="Visual-servo hardware-in-the-loop bench.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)

    demo = sub.add_parser("demo", help="drive the emulated pulse card through a joint trajectory")
    demo.add_argument("--bench", type=Path, help="bench TOML with a [driver] table (default: built-in 5-DOF arm)")
    demo.add_argument("--device", help="a real card's serial device or pyserial URL (default: start the emulator)")

    run = sub.add_parser("run", help="the pick-and-place run (default: the 8 objects on the emulated bench)")
    run.add_argument("scenario", nargs="?", type=Path, metavar="SCENARIO",
                     help="scenario TOML (default: built-in pick-and-place of the 8 objects)")
    run.add_argument("--bench", type=Path, help="bench TOML (default: built-in emulated 5-DOF pulse-card bench)")
    run.add_argument("--out", type=Path, metavar="RUN.mcap", help="recording to write (run.mcap)")
    run.add_argument("--seed", type=int, help="seed (default: the scenario's)")
    run.add_argument("--realtime", action="store_true", help="fixed period on the wall clock (default: lockstep)")
    run.add_argument("--summary", type=Path, metavar="RUN.json", help="also write the summary JSON here")

    devices = sub.add_parser("devices", help="list serial ports, cameras and CAN interfaces this machine has")
    devices.add_argument("--scan-dynamixel", metavar="PORT",
                         help="find every Dynamixel servo on PORT (a broadcast PING at each common baud rate)")
    devices.add_argument("--baudrate", type=int, action="append", choices=_DYNAMIXEL_BAUDRATES, metavar="BAUD",
                         help="with --scan-dynamixel: scan only this rate (repeatable; default: all common ones)")

    emulate = sub.add_parser("emulate", help="serve an emulated device (pulse-card: on a pseudo-terminal; bench: "
                                             "the card, MJPEG cameras over HTTP and the simulated world)")
    emulate.add_argument("device", choices=["pulse-card", "bench", "dynamixel"], help="what to emulate")
    emulate.add_argument("--ids", type=_servo_ids, default=(1, 2, 3, 4, 5, 6), metavar="IDS",
                         help="dynamixel: the servos' IDs, e.g. 1-6 or 1,3,5 (1-6)")
    emulate.add_argument("--axes", type=int, default=6, choices=range(1, 9), metavar="N",
                         help="axes 1-8 (6: the built-in bench's 5 joints and its gripper)")
    emulate.add_argument("--mode", choices=["lockstep", "realtime"], default="realtime",
                         help="realtime follows the wall clock (default); lockstep integrates each MOVE's period")
    emulate.add_argument("--seed", type=_seed, help="seed for injected faults (0); bench: also the work cell's "
                         "(default: the scenario's)")
    emulate.add_argument("--corrupt", type=_probability, default=0.0, metavar="P",
                         help="probability of a flipped bit per frame, each direction (0)")
    emulate.add_argument("--drop", type=_probability, default=0.0, metavar="P",
                         help="probability of a lost frame, each direction (0)")
    emulate.add_argument("--bench", dest="bench_file", type=Path, metavar="BENCH",
                         help="bench: the bench TOML to emulate (default: the built-in one)")
    emulate.add_argument("--scenario", type=Path, metavar="SCENARIO",
                         help="bench: the scenario whose work cell the world holds (default: the built-in one)")
    emulate.add_argument("--fps", type=_fps, default=30.0, help="bench: camera frame rate (30)")
    emulate.add_argument("--write-bench", type=Path, metavar="OUT.toml",
                         help="bench: write a physical bench file pointing at the emulated devices")
    emulate.add_argument("--placements", type=Path, metavar="OUT.json",
                         help="bench: on exit, write where each released object really went")

    bench = sub.add_parser("bench", help="run the benchmarks and print their figures")
    bench.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.add_argument("--json", action="store_true", help="one JSON object per benchmark")

    conformance = sub.add_parser("conformance", help="check that a device implements its protocol (never moves it)")
    conformance.add_argument("device_kind", choices=["pulse-card", "dynamixel"],
                             help="which protocol to check (dynamixel: Protocol 2.0 servos, never energised)")
    conformance.add_argument("device", help="serial device or pyserial URL, e.g. /dev/ttyUSB0")
    conformance.add_argument("--json", action="store_true", help="one JSON object per check")
    conformance.add_argument("--reply-timeout", type=_reply_timeout, default=0.05, metavar="S",
                             help="seconds to await each reply (0.05)")
    conformance.add_argument("--baudrate", type=int, default=1_000_000,
                             choices=sorted(set(_BAUDRATES) | set(_DYNAMIXEL_BAUDRATES)), metavar="BAUD",
                             help="serial rate (1000000): pulse card " + ", ".join(map(str, _BAUDRATES))
                             + "; dynamixel " + ", ".join(map(str, _DYNAMIXEL_BAUDRATES)))
    conformance.add_argument("--ids", type=_servo_ids, metavar="IDS",
                             help="dynamixel: servos to check, e.g. 1-6 (default: whoever answers a broadcast PING)")

    train = sub.add_parser("train-shapes", help="train the SVM shape classifier on rendered work cells")
    train.add_argument("--out", type=Path, metavar="PATH",
                       help="model file (default: ~/.cache/visual-servo-hil/shapes-LABELS-v1.model)")
    train.add_argument("--seed", type=int, default=0, help="seed of the scenes (0)")
    train.add_argument("--scenes", type=int, default=60, metavar="N", help="training scenes, 3 views each (60)")
    train.add_argument("--labels", choices=["tsai", "pan"], default="tsai",
                       help="tsai: sphere/cube/round_hole/square_hole; pan: circle/square/triangle/cross (tsai)")

    orient = sub.add_parser("orient", help="orientation of the largest object in each image (Tsai Sec. III)")
    orient.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, ...)")
    orient.add_argument("--method", choices=["projection", "moments", "minarearect"], default="projection",
                        help="estimator (projection: Tsai eqs. 1-5)")
    orient.add_argument("--shape", choices=["square", "rectangle", "polygon"], default="square",
                        help="square: [-45, 45] deg (eq. 5); rectangle: (-90, 90]; polygon: modulo --symmetry-deg")
    orient.add_argument("--symmetry-deg", type=float, metavar="DEG", help="a polygon's symmetry, e.g. 45 (180)")
    orient.add_argument("--json", action="store_true", help="one JSON object per image")

    inspect = sub.add_parser("inspect", help="channels, counts, rates, duration, metadata and salvage of a recording")
    inspect.add_argument("recording", type=Path, metavar="RUN.mcap", help="the recording")
    inspect.add_argument("--json", action="store_true", help="one JSON object")

    recover = sub.add_parser("recover", help="rewrite a truncated recording's readable part as a complete file")
    recover.add_argument("recording", type=Path, metavar="RUN.mcap", help="the (truncated) recording")
    recover.add_argument("-o", "--output", type=Path, required=True, metavar="FIXED.mcap", help="the file to write")

    replay = sub.add_parser("replay", help="open a recorded run in the Rerun viewer, or save it as .rrd")
    replay.add_argument("recording", type=Path, metavar="RUN.mcap", help="the recording")
    replay.add_argument("--save", type=Path, metavar="RUN.rrd", help="write an .rrd instead of opening the viewer")
    replay.add_argument("--recover", action="store_true", help="salvage a truncated recording's complete chunks")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (2 for bad input, 1 for a device failure)."""
    args = _build_parser().parse_args(argv)
    try:
        if args.command == "demo":
            from hil.tools.demo import run_demo

            return run_demo(args.bench, args.device)
        if args.command == "run":
            from hil.run.bench_run import run_cli as run_pick_place

            return run_pick_place(args.scenario, args.bench, args.out, args.seed, args.realtime, args.summary)
        if args.command == "devices":
            if args.scan_dynamixel is not None:
                from hil.tools.dynamixel import SCAN_BAUDRATES, print_scan, scan_dynamixel

                print_scan(scan_dynamixel(args.scan_dynamixel, tuple(args.baudrate or SCAN_BAUDRATES)))
                return 0
            if args.baudrate:
                print("hil devices: error: --baudrate goes with --scan-dynamixel", file=sys.stderr)
                return 2
            from hil.tools.devices import list_devices

            return list_devices()
        if args.command == "emulate":
            if args.device == "bench":
                from hil.emulated.twin import serve_bench
                from hil.run.config import load_bench, load_scenario

                bench_cfg, scenario = load_bench(args.bench_file), load_scenario(args.scenario)
                return serve_bench(bench_cfg, scenario, seed=args.seed, fps=args.fps, write_bench=args.write_bench,
                                   placements=args.placements, corrupt=args.corrupt, drop=args.drop)
            if args.device == "dynamixel":
                from hil.emulated.serve import serve_dynamixel

                return serve_dynamixel(args.ids, args.mode, args.seed or 0, args.corrupt, args.drop)
            from hil.emulated.serve import serve_pulse_card

            return serve_pulse_card(args.axes, args.mode, args.seed or 0, args.corrupt, args.drop)
        if args.command == "bench":
            from hil.tools.benchmarks import run_benchmarks

            return run_benchmarks(args.names, args.quick, args.json)
        if args.command == "train-shapes":
            from hil.tools.train_shapes import train_shapes

            return train_shapes(args.out, args.seed, args.scenes, args.labels)
        if args.command == "conformance":
            allowed = _DYNAMIXEL_BAUDRATES if args.device_kind == "dynamixel" else _BAUDRATES
            if args.baudrate not in allowed:
                print(f"hil conformance: error: --baudrate {args.baudrate} is not a {args.device_kind} rate; "
                      f"choose from {', '.join(map(str, allowed))}", file=sys.stderr)
                return 2
            if args.device_kind == "dynamixel":
                from hil.tools.dynamixel import run_dynamixel_conformance

                return run_dynamixel_conformance(args.device, args.baudrate, args.ids, args.json)
            from hil.tools.pulse_card_conformance import run_cli

            return run_cli(args.device_kind, args.device, args.reply_timeout, args.json, args.baudrate)
        if args.command == "orient":
            from hil.tools.orient import run_orient

            return run_orient(args.images, args.method, args.shape, args.json, args.symmetry_deg)
        if args.command == "inspect":
            from hil.tools.recordings import run_inspect

            return run_inspect(args.recording, args.json)
        if args.command == "recover":
            from hil.tools.recordings import run_recover

            return run_recover(args.recording, args.output)
        if args.command == "replay":
            from hil.tools.replay import run_replay

            return run_replay(args.recording, args.save, args.recover)
    except BenchConfigError as exc:
        print(f"hil {args.command}: {exc}", file=sys.stderr)
        return 2
    except DriverError as exc:
        print(f"hil {args.command}: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ConfigError) else 1
    except KeyboardInterrupt:
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
