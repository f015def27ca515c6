"""`hil emulate`: serve an emulated device (pulse card, Dynamixel bus) or a whole emulated bench."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hil.cli import arguments

#: `hil emulate can --arm`: the built-in CAN arms and their bench files (hil/configs/)
CAN_ARMS = {"tsai5": "can_5dof.toml", "ra605": "can_ra605.toml"}


def add_parser(sub: Any) -> None:
    """Register `hil emulate`."""
    emulate = sub.add_parser("emulate", help="serve an emulated device (pulse-card: on a pseudo-terminal; bench: "
                                             "the card, MJPEG cameras over HTTP and the simulated world; can: "
                                             "CiA 402 drives over socketcand)")
    emulate.add_argument("device", choices=["pulse-card", "bench", "dynamixel", "can"], help="what to emulate")
    emulate.add_argument("--ids", type=arguments.servo_ids, default=(1, 2, 3, 4, 5, 6), metavar="IDS",
                         help="dynamixel: the servos' IDs, e.g. 1-6 or 1,3,5 (1-6)")
    emulate.add_argument("--nodes", type=arguments.node_ids, metavar="IDS",
                         help="can: the drives' node IDs in bus order (joints, then a gripper drive), e.g. 1-6 or "
                              "1,3,5; fewer IDs emulate only the first drives (default: the bench file's)")
    emulate.add_argument("--arm", choices=sorted(CAN_ARMS), default="tsai5",
                         help="can: which built-in CAN arm (tsai5: " + CAN_ARMS["tsai5"] + ", ra605: " +
                              CAN_ARMS["ra605"] + "; --bench BENCH overrides it)")
    emulate.add_argument("--port", type=arguments.tcp_port, default=0, metavar="PORT",
                         help="can: the socketcand TCP port on 127.0.0.1 (0: a free one, printed on the first line)")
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
                         help="bench: the bench TOML to emulate (default: the built-in one); can: the bench file "
                              "whose [driver] table (driver = \"can_arm\") describes the drives")
    emulate.add_argument("--scenario", type=Path, metavar="SCENARIO",
                         help="bench: the scenario whose work cell the world holds (default: the built-in one)")
    emulate.add_argument("--faults", type=Path, metavar="PLAN.toml",
                         help="bench: a fault plan (a [faults] table, as `hil run --faults`): its wire faults and its "
                              "faults at periods on the twin's clock")
    emulate.add_argument("--calibration", choices=["camera", "hand-eye", "reference-pixel"],
                         help="bench: set the twin up to rehearse a calibration (`hil calibrate ...`): camera: a "
                              "person moves --board in front of --board-camera; hand-eye: the ArUco board on the "
                              "table; reference-pixel: a sphere under the ready pose")
    emulate.add_argument("--fps", type=arguments.fps, default=30.0, help="bench: camera frame rate (30)")
    emulate.add_argument("--write-bench", type=Path, metavar="OUT.toml",
                         help="bench: write a physical bench file pointing at the emulated devices")
    emulate.add_argument("--placements", type=Path, metavar="OUT.json",
                         help="bench: on exit, write where each released object really went")
    emulate.add_argument("--board", metavar="SPEC",
                         help="bench, --calibration camera: the board the person holds, as `hil calibrate camera "
                              "--board` (default charuco:7x5:0.03:0.022)")
    emulate.add_argument("--board-camera", choices=["overhead", "gripper"], default="gripper",
                         help="bench: the camera the calibration board is held in front of (gripper)")
    emulate.add_argument("--board-motion", choices=["sweep", "flat", "corner"], default="sweep",
                         help="bench: how the board moves (sweep; flat and corner rehearse a refused calibration)")
    emulate.set_defaults(func=_emulate)


def _emulate(args: Any) -> int:
    if args.device == "can":
        return _emulate_can(args)
    if args.device == "bench":
        from hil.emulated.twin import serve_bench
        from hil.run import load_bench, load_scenario
        from hil.run.config_files import BenchConfigError
        from hil.run.fault_plan import load_fault_plan

        board = None
        if args.board is not None and args.calibration != "camera":
            raise BenchConfigError("--board is the board of a camera calibration's rehearsal: add --calibration camera")
        if args.calibration == "camera":
            from hil.calibration.board import Board, BoardSpecError, parse_board
            from hil.cli.calibrate_camera import DEFAULT_BOARD

            try:
                board = Board(parse_board(args.board or DEFAULT_BOARD))
            except BoardSpecError as exc:
                raise BenchConfigError(str(exc)) from None
        bench_cfg, scenario = load_bench(args.bench_file), load_scenario(args.scenario)
        return serve_bench(bench_cfg, scenario, seed=args.seed, fps=args.fps, write_bench=args.write_bench,
                           placements=args.placements, corrupt=args.corrupt, drop=args.drop,
                           plan=None if args.faults is None else load_fault_plan(args.faults), board=board,
                           board_camera=args.board_camera, board_motion=args.board_motion,
                           cell=_calibration_cell(args.calibration, bench_cfg))
    if args.device == "dynamixel":
        from hil.emulated.serve import serve_dynamixel

        return serve_dynamixel(args.ids, args.mode, args.seed or 0, args.corrupt, args.drop)
    from hil.emulated.serve import serve_pulse_card

    return serve_pulse_card(args.axes, args.mode, args.seed or 0, args.corrupt, args.drop)


def _calibration_cell(procedure: str | None, bench: Any) -> Any:
    """The table a calibration rehearsal needs (None: the scenario's work cell)."""
    if procedure == "hand-eye":
        from hil.calibration.hand_eye_run import hand_eye_cell

        return hand_eye_cell(bench)
    if procedure == "reference-pixel":
        from hil.calibration.reference_pixel import reference_cell

        return reference_cell(bench)
    return None


def _emulate_can(args: Any) -> int:
    from hil.emulated.serve import serve_can
    from hil.run.config_files import BenchConfigError, builtin_config, driver_entry, load_toml

    path = args.bench_file if args.bench_file is not None else builtin_config(CAN_ARMS[args.arm])
    config = load_toml(path)
    entry = driver_entry(config, path)
    if entry.get("driver") != "can_arm":
        raise BenchConfigError(f"{path}: [driver] driver is {entry.get('driver')!r}; hil emulate can needs \"can_arm\"")
    bench = config.get("bench") if isinstance(config.get("bench"), dict) else {}
    period_s = float(bench.get("period_s", 0.02))
    label = f"CAN arm {args.arm}" if args.bench_file is None else f"CAN arm of {path}"
    return serve_can(entry, args.nodes, args.mode, args.seed or 0, period_s=period_s, corrupt=args.corrupt,
                     drop=args.drop, port=args.port, label=label)
