"""`hil emulate`: serve an emulated device (pulse card, Dynamixel bus) or a whole emulated bench."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hil.cli import arguments


def add_parser(sub: Any) -> None:
    """Register `hil emulate`."""
    emulate = sub.add_parser("emulate", help="serve an emulated device (pulse-card: on a pseudo-terminal; bench: "
                                             "the card, MJPEG cameras over HTTP and the simulated world)")
    emulate.add_argument("device", choices=["pulse-card", "bench", "dynamixel"], help="what to emulate")
    emulate.add_argument("--ids", type=arguments.servo_ids, default=(1, 2, 3, 4, 5, 6), metavar="IDS",
                         help="dynamixel: the servos' IDs, e.g. 1-6 or 1,3,5 (1-6)")
    emulate.add_argument("--axes", type=int, default=6, choices=range(1, 9), metavar="N",
                         help="axes 1-8 (6: the built-in bench's 5 joints and its gripper)")
    emulate.add_argument("--mode", choices=["lockstep", "realtime"], default="realtime",
                         help="realtime follows the wall clock (default); lockstep integrates each MOVE's period")
    emulate.add_argument("--seed", type=arguments.seed, help="seed for injected faults (0); bench: also the work "
                         "cell's (default: the scenario's)")
    emulate.add_argument("--corrupt", type=arguments.probability, default=0.0, metavar="P",
                         help="probability of a flipped bit per frame, each direction (0)")
    emulate.add_argument("--drop", type=arguments.probability, default=0.0, metavar="P",
                         help="probability of a lost frame, each direction (0)")
    emulate.add_argument("--bench", dest="bench_file", type=Path, metavar="BENCH",
                         help="bench: the bench TOML to emulate (default: the built-in one)")
    emulate.add_argument("--scenario", type=Path, metavar="SCENARIO",
                         help="bench: the scenario whose work cell the world holds (default: the built-in one)")
    emulate.add_argument("--fps", type=arguments.fps, default=30.0, help="bench: camera frame rate (30)")
    emulate.add_argument("--write-bench", type=Path, metavar="OUT.toml",
                         help="bench: write a physical bench file pointing at the emulated devices")
    emulate.add_argument("--placements", type=Path, metavar="OUT.json",
                         help="bench: on exit, write where each released object really went")
    emulate.set_defaults(func=_emulate)


def _emulate(args: Any) -> int:
    if args.device == "bench":
        from hil.emulated.twin import serve_bench
        from hil.run import load_bench, load_scenario

        bench_cfg, scenario = load_bench(args.bench_file), load_scenario(args.scenario)
        return serve_bench(bench_cfg, scenario, seed=args.seed, fps=args.fps, write_bench=args.write_bench,
                           placements=args.placements, corrupt=args.corrupt, drop=args.drop)
    if args.device == "dynamixel":
        from hil.emulated.serve import serve_dynamixel

        return serve_dynamixel(args.ids, args.mode, args.seed or 0, args.corrupt, args.drop)
    from hil.emulated.serve import serve_pulse_card

    return serve_pulse_card(args.axes, args.mode, args.seed or 0, args.corrupt, args.drop)
