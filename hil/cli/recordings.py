"""`hil inspect`, `hil recover`, `hil replay`: a recorded run's contents, salvage and Rerun replay."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil inspect`, `hil recover` and `hil replay`."""
    inspect = sub.add_parser("inspect", help="channels, counts, rates, duration, metadata and salvage of a recording")
    inspect.add_argument("recording", type=Path, metavar="RUN.mcap", help="the recording")
    inspect.add_argument("--json", action="store_true", help="one JSON object")
    inspect.set_defaults(func=_inspect)

    recover = sub.add_parser("recover", help="rewrite a truncated recording's readable part as a complete file")
    recover.add_argument("recording", type=Path, metavar="RUN.mcap", help="the (truncated) recording")
    recover.add_argument("-o", "--output", type=Path, required=True, metavar="FIXED.mcap", help="the file to write")
    recover.set_defaults(func=_recover)

    replay = sub.add_parser("replay", help="open a recorded run in the Rerun viewer, or save it as .rrd")
    replay.add_argument("recording", type=Path, metavar="RUN.mcap", help="the recording")
    replay.add_argument("--save", type=Path, metavar="RUN.rrd", help="write an .rrd instead of opening the viewer")
    replay.add_argument("--recover", action="store_true", help="salvage a truncated recording's complete chunks")
    replay.set_defaults(func=_replay)


def _inspect(args: Any) -> int:
    from hil.tools.recordings import run_inspect

    return run_inspect(args.recording, args.json)


def _recover(args: Any) -> int:
    from hil.tools.recordings import run_recover

    return run_recover(args.recording, args.output)


def _replay(args: Any) -> int:
    from hil.tools.replay import run_replay

    return run_replay(args.recording, args.save, args.recover)
