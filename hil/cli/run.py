"""`hil run`: the pick-and-place run on the bench a bench file describes (default: the emulated one)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from hil.run.config_files import BenchConfigError


def add_parser(sub: Any) -> None:
    """Register `hil run`."""
    run = sub.add_parser("run", help="a scenario's run (default: the 8-object pick-and-place on the emulated bench)")
    run.add_argument("scenario", nargs="?", type=Path, metavar="SCENARIO",
                     help="scenario TOML (default: built-in pick-and-place of the 8 objects)")
    run.add_argument("--bench", type=Path, help="bench TOML (default: built-in emulated 5-DOF pulse-card bench)")
    run.add_argument("--out", type=Path, metavar="RUN.mcap", help="recording to write (run.mcap)")
    run.add_argument("--seed", type=int, help="seed (default: the scenario's)")
    run.add_argument("--realtime", action="store_true", help="fixed period on the wall clock (default: lockstep)")
    run.add_argument("--summary", type=Path, metavar="RUN.json", help="also write the summary JSON here")
    run.add_argument("--faults", type=Path, metavar="PLAN.toml",
                     help="a fault plan (a [faults] table: wire faults, device and camera faults at periods); "
                          "replaces the scenario's [faults]")
    run.add_argument("--twin", type=Path, metavar="TRUTH.toml",
                     help="emulated bench only: build the world from this bench file instead (its arm, cameras and "
                          "gripper camera mount: the truth a calibrated bench file is rehearsed against)")
    run.set_defaults(func=lambda a: run_cli(a.scenario, a.bench, a.out, a.seed, a.realtime, a.summary, a.faults,
                                            a.twin))


def run_cli(scenario: Path | None, bench_path: Path | None, out: Path | None, seed: int | None, realtime: bool,
            summary: Path | None, faults: Path | None = None, twin: Path | None = None) -> int:
    """`hil run`: exit 0 on success, 1 on a fault or unmet success criteria, 2 on bad input."""
    from control.vision.classifier import ModelError
    from hil.run import load_bench, load_scenario, run_bench
    from hil.run.fault_plan import load_fault_plan

    bench = load_bench(bench_path)
    sc = load_scenario(scenario)
    plan = None if faults is None else load_fault_plan(faults)
    truth = None if twin is None else load_bench(twin)
    if seed is not None and seed < 0:
        raise BenchConfigError(f"--seed must be >= 0, got {seed}")
    out = out or Path("run.mcap")
    if not out.parent.is_dir():
        raise BenchConfigError(f"--out {out}: no such directory {out.parent}")
    if summary is not None and not summary.parent.is_dir():
        raise BenchConfigError(f"--summary {summary}: no such directory {summary.parent}")
    try:
        result = run_bench(bench, sc, out, seed=seed, realtime=realtime or None, progress=sys.stderr, plan=plan,
                           twin=truth)
    except ModelError as exc:
        print(f"hil run: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(result.summary(), indent=2)
    print(text)
    if summary is not None:
        try:
            summary.write_text(text + "\n")
        except OSError as exc:  # the run and its recording are done; only the copy of the summary failed
            print(f"hil run: --summary {summary}: cannot write ({exc.strerror or exc})", file=sys.stderr)
            return 2
    for f in result.faults:
        print(f"hil run: stopped at period {f.period}: {f.device}: {f.cause}", file=sys.stderr)
    return 0 if result.success else 1


