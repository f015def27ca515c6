"""Benchmark: seeded fuzzing of every parser that reads outside bytes, `count` inputs each.

The parsers (benchmarks/fuzzing/, one module each): the emulated pulse card's receiver and command
handler, the pulse-card driver's reply path, the emulated Dynamixel bus's packet parser and
dispatcher, the Dynamixel driver's receive halves and the whole driver, the emulated CiA 402
drives' receiver, the CAN arm driver's received-frame path, the socketcand server's command
parser, the recording reader and its salvage, the bench and scenario loaders and the model-file
loader. Each input is random bytes or a mutation of a valid input (bit flips, truncation,
insertion, duplicated or spliced frames, length fields that lie, ...); each parser reports its
inputs, rejected, accepted (valid after mutation, and the target's oracle agreed), crashes (an
exception that is not the parser's documented error, or garbage accepted as valid), hangs (an
input over 1 s that also spent half of it on the CPU, or over 10 s), stalls (over 1 s of wall
time but not on the CPU: the machine did not run the process) and its slowest input in ms (wall
and CPU). The Dynamixel burst stream (every intact packet back,
in order) adds its lost and forged packets. `workers` > 1 runs parsers in that many processes
(the counts do not change; each input's time is its own process's).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from benchmarks.fuzzing import (
    can_driver,
    can_drives,
    config_loaders,
    dynamixel_driver,
    dynamixel_packets,
    mcap_reader,
    model_file,
    pulse_card_driver,
    pulse_card_emulator,
    socketcand,
)
from benchmarks.fuzzing.tally import Tally, Watchdog

#: name -> fuzz(count, seed, watchdog) -> Tally, the slowest per input first (so that workers share evenly)
TARGETS: dict[str, Callable[[int, int, Watchdog | None], Tally]] = {
    "mcap_reader": mcap_reader.fuzz,
    "scenario_loader": config_loaders.fuzz_scenario,
    "bench_loader": config_loaders.fuzz_bench,
    "dynamixel_driver": dynamixel_driver.fuzz_driver,
    "model_file": model_file.fuzz,
    "pulse_card_driver": pulse_card_driver.fuzz,
    "dynamixel_receive": dynamixel_driver.fuzz_receive,
    "can_driver": can_driver.fuzz,
    "can_drives": can_drives.fuzz,
    "socketcand_server": socketcand.fuzz,
    "pulse_card_emulator": pulse_card_emulator.fuzz,
    "dynamixel_emulator": dynamixel_packets.fuzz,
}
HARD_LIMIT_S = 120.0
"""One input running this long ends the process with every thread's stack (a real hang)."""


def fuzz_one(name: str, count: int, seed: int) -> Tally:
    """One parser's run under a watchdog (what a worker process runs). A run that fails outside its inputs
    (its set-up) is reported as one crash of that parser, so that the other parsers' figures still come."""
    with Watchdog(HARD_LIMIT_S) as watchdog:
        try:
            tally = TARGETS[name](count, seed, watchdog)
        except Exception as exc:
            tally = Tally(name)
            tally.crash(f"the fuzz run itself failed: {type(exc).__name__}: {exc}", None)
    tally.watchdog = None
    return tally


def run(count: int, seed: int = 0, names: Sequence[str] | None = None, workers: int = 1,
        progress: Callable[[str], None] | None = None) -> dict[str, float]:
    """`count` inputs into each parser (all, or `names`); figures by parser (see the module docstring)."""
    chosen = list(names) if names is not None else list(TARGETS)
    unknown = [n for n in chosen if n not in TARGETS]
    if unknown:
        raise ValueError(f"unknown parser {', '.join(unknown)}; choose from {', '.join(TARGETS)}")
    start = time.perf_counter()
    tallies: dict[str, Tally] = {}

    def done(tally: Tally) -> None:
        tallies[tally.name] = tally
        if progress is not None:
            progress(f"fuzz_parsers: {tally}")

    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(fuzz_one, name, count, seed) for name in chosen]
            for future in futures:
                done(future.result())
    else:
        for name in chosen:
            done(fuzz_one(name, count, seed))
    figures: dict[str, float] = {}
    for name in chosen:
        figures.update(tallies[name].figures())
    if "dynamixel_emulator" in chosen:
        burst = dynamixel_packets.stream(count, seed)
        figures.update({"dynamixel_stream.intact": float(burst.expected), "dynamixel_stream.lost": float(burst.lost),
                        "dynamixel_stream.forged": float(burst.forged)})
    figures.update({"total.inputs": float(sum(t.inputs for t in tallies.values())),
                    "total.crashes": float(sum(t.crashes for t in tallies.values())),
                    "total.hangs": float(sum(t.hangs for t in tallies.values())),
                    "total.stalls": float(sum(t.stalls for t in tallies.values())),
                    "total.wall_s": time.perf_counter() - start})
    return figures
