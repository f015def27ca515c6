"""`hil campaign`: one emulated run per seed (and per fault plan), in worker processes or on Ray; resumable
(hil/tools/campaign.py)."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hil.tools.campaign_run import DEFAULT_RUNNER


def _seeds(text: str) -> tuple[int, ...]:
    from hil.tools.campaign import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def add_parser(sub: Any) -> None:
    """Register `hil campaign`."""
    p = sub.add_parser("campaign", help="the scenario once per seed (and per fault plan) on the emulated bench, in "
                                        "parallel; a table, an aggregate and a plot; resumable")
    p.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML (as `hil run` takes it)")
    p.add_argument("--bench", type=Path, help="bench TOML (default: built-in emulated 5-DOF pulse-card bench)")
    p.add_argument("--seeds", type=_seeds, required=True, metavar="SEEDS",
                   help="seeds to run, as 0-999, 7 or 0-4,10,12-13 (each is the run's --seed)")
    p.add_argument("--faults", type=Path, action="append", default=[], metavar="PLAN.toml",
                   help="a fault plan (repeatable: every seed runs under each; named by the file's stem); "
                        "default: no fault ('none')")
    p.add_argument("--workers", type=_positive_int, metavar="N",
                   help="runs at once (default: the CPUs; on a Ray cluster, its CPUs)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run each run as a Ray task: on the cluster at ADDRESS, or alone a local Ray started here "
                        "(pip install 'visual-servo-hil[ray]')")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="campaign directory (runs, table, plot); the same DIR resumes an interrupted campaign")
    p.add_argument("--timeout", type=_seconds, metavar="S",
                   help="per-run wall-time limit before a run is killed as hung (default: 120 s + the scenario's "
                        "max_periods x period at half real time)")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the aggregate JSON here")
    p.add_argument("--runner", default=DEFAULT_RUNNER, metavar="MODULE:FUNCTION",
                   help=f"the per-run function (default {DEFAULT_RUNNER}: the real `hil run`)")
    p.set_defaults(func=_campaign)


class _Bar:
    """The progress bar (tqdm, on stderr; off when stderr is not a terminal, or without tqdm)."""

    def __init__(self) -> None:
        self.bar: Any = None
        self.counts = {"ok": 0, "failed": 0, "crashed": 0, "hung": 0}

    def started(self, total: int, recorded: int) -> None:
        try:
            from tqdm import tqdm
        except ImportError:
            return
        self.bar = tqdm(total=total, initial=recorded, unit="run", file=sys.stderr, disable=None,
                        dynamic_ncols=True, desc="hil campaign")

    def finished(self, row: Any) -> None:
        self.counts[row.status] = self.counts.get(row.status, 0) + 1
        if self.bar is not None:
            self.bar.set_postfix(self.counts, refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt (as Ctrl-C does) while the campaign runs, so that it stops cleanly."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _campaign(args: Any) -> int:
    from hil.tools.campaign import CampaignSpec, run_campaign
    from hil.tools.campaign_store import CampaignStore

    if args.json is not None and not args.json.parent.is_dir():
        print(f"hil campaign: --json {args.json}: no such directory {args.json.parent}", file=sys.stderr)
        return 2
    spec = CampaignSpec(scenario=args.scenario, seeds=args.seeds, bench=args.bench, faults=tuple(args.faults),
                        timeout_s=args.timeout)
    bar = _Bar()
    try:
        with _sigterm_interrupts():
            result = run_campaign(spec, args.out, workers=args.workers, ray_address=args.ray, runner=args.runner,
                                  progress=bar)
    except KeyboardInterrupt:
        bar.close()
        recorded = len(list((CampaignStore(args.out).root / "runs").glob("*/*.row.json")))
        print(f"hil campaign: interrupted; {recorded} runs recorded in {args.out} (table rebuilt): run the same "
              "command again to resume", file=sys.stderr)
        return 130
    bar.close()
    for line in result.aggregate.lines():
        print(line)
    resumed = f" ({result.resumed} recorded before)" if result.resumed else ""
    print(f"ran {result.ran} runs{resumed}, limit {result.timeout_s:g} s per run; "
          + ", ".join(f"{k}: {v}" for k, v in result.files.items()))
    if result.plot_note:
        print(f"hil campaign: {result.plot_note}", file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json.dumps(result.aggregate.to_json(), indent=1) + "\n")
    return result.exit_code
