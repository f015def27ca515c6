"""`hil faults`: the fault campaign (hil/tools/fault_campaign.py): one table, a Markdown and a JSON file."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil faults`."""
    faults = sub.add_parser("faults", help="inject every fault class of every emulated arm mid-task and judge "
                                           "detection, safe stop, recording and survival")
    faults.add_argument("--bench", action="append", metavar="BENCH",
                        help="a bench file or a built-in one (repeatable; default: pulse_card_5dof.toml, "
                             "dynamixel_5dof.toml, can_5dof.toml)")
    faults.add_argument("--only", action="append", metavar="FAULT", help="only this fault class (repeatable)")
    faults.add_argument("--list", action="store_true", help="list each bench's fault classes and stop")
    faults.add_argument("--markdown", type=Path, metavar="FAULTS.md", help="write the Markdown report here")
    faults.add_argument("--json", type=Path, metavar="FAULTS.json", help="write the rows as JSON here")
    faults.add_argument("--keep", type=Path, metavar="DIR",
                        help="keep every run's plan, scenario and recording in DIR (default: a temporary one)")
    faults.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the runs and their wire faults (0)")
    faults.set_defaults(func=_faults)


def _faults(args: Any) -> int:
    from hil.tools.fault_campaign import (
        DEFAULT_BENCHES,
        fault_classes,
        print_progress,
        run_campaign,
        table,
        write_reports,
    )

    benches = args.bench or list(DEFAULT_BENCHES)
    if args.seed < 0:
        print(f"hil faults: --seed {args.seed} is not a seed (an integer >= 0)", file=sys.stderr)
        return 2
    for path in (args.markdown, args.json):
        if path is not None and not path.parent.is_dir():
            print(f"hil faults: {path}: no such directory {path.parent}", file=sys.stderr)
            return 2
    if args.list:
        for bench in benches:
            print(f"{bench}: {', '.join(f.name for f in fault_classes(bench))}")
        return 0
    if args.keep is not None and not args.keep.is_dir():
        print(f"hil faults: --keep {args.keep}: no such directory", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or Path(tmp)
        rows = run_campaign(benches, workdir, seed=args.seed, only=args.only or (), progress=print_progress(sys.stderr))
    print(table(rows))
    print(f"hil faults: {sum(r.passed for r in rows)} of {len(rows)} fault classes pass, "
          f"{sum(r.detected for r in rows)} of {len(rows)} detected")
    write_reports(rows, args.markdown, args.json)
    return 0 if rows and all(r.passed for r in rows) else 1
