"""`hil bench`: run the benchmarks in benchmarks/ and print their figures."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import TextIO

from benchmarks import pulse_card_roundtrip

#: name -> (runner(quick) -> figures, one-line description)
BENCHMARKS: dict[str, tuple[Callable[[bool], dict[str, float]], str]] = {
    "pulse_card_roundtrip": (
        lambda quick: pulse_card_roundtrip.run(count=100 if quick else 500, repeats=3 if quick else 5),
        "MOVE/STATUS round trips through the pty, driver to emulated card (medians)",
    ),
}


def run_benchmarks(names: list[str] | None, quick: bool, as_json: bool, out: TextIO = sys.stdout) -> int:
    """Run the named benchmarks (all by default) and print their figures."""
    chosen = names or list(BENCHMARKS)
    unknown = [n for n in chosen if n not in BENCHMARKS]
    if unknown:
        print(f"hil bench: unknown benchmark {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}",
              file=sys.stderr)
        return 2
    for name in chosen:
        runner, what = BENCHMARKS[name]
        figures = runner(quick)
        if as_json:
            print(json.dumps({"benchmark": name, **figures}), file=out)
        else:
            print(f"{name}: {what}", file=out)
            for key, value in figures.items():
                print(f"  {key:<28} {value:12.2f}", file=out)
    return 0
