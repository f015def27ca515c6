"""`hil bench`: run the benchmarks in benchmarks/ and print their figures."""

from __future__ import annotations

from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil bench`."""
    bench = sub.add_parser("bench", help="run the benchmarks and print their figures")
    bench.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.add_argument("--json", action="store_true", help="one JSON object per benchmark")
    bench.set_defaults(func=_bench)


def _bench(args: Any) -> int:
    from hil.tools.benchmarks import run_benchmarks

    return run_benchmarks(args.names, args.quick, args.json)
