"""`hil demo`: drive the emulated pulse card (or a real one) through a joint trajectory."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil demo`."""
    demo = sub.add_parser("demo", help="drive the emulated pulse card through a joint trajectory")
    demo.add_argument("--bench", type=Path, help="bench TOML with a [driver] table (default: built-in 5-DOF arm)")
    demo.add_argument("--device", help="a real card's serial device or pyserial URL (default: start the emulator)")
    demo.set_defaults(func=_demo)


def _demo(args: Any) -> int:
    from hil.tools.demo import run_demo

    return run_demo(args.bench, args.device)
