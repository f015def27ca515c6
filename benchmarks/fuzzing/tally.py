"""Per-parser counts of one fuzz run: inputs, rejected, accepted, crashes, hangs, slowest input.

A target feeds each input through `Tally.feed` with the parser's documented error types: the
parse function returns True (accepted) or False (rejected without raising, as stream parsers
do); a documented error is a rejection; `GarbageAccepted` (the target's oracle) and any other
exception are crashes. Each input is timed with `time.perf_counter` and `time.thread_time`: over
`HANG_S` of wall time is a hang if it also took half that of CPU (a parser that loops) or ran
past `STALL_S` (one that blocks); otherwise it is a stall, counted apart: a loaded machine that
did not schedule the process, which is not the parser's doing (seen at a load of 6 on 2 cores:
inputs of 3 ms took 1-2 s). Every parser here is fed from memory (or a port with a deadline), so
an input cannot block for ever; a `Watchdog` makes sure of it: if one input ever runs past its
limit, it dumps every thread's stack and ends the process (the script fails loudly instead of
never finishing).
"""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType

HANG_S = 1.0
"""An input that takes longer than this [s] and half of it on the CPU counts as a hang."""
STALL_S = 10.0
"""An input that takes longer than this [s] counts as a hang whatever its CPU time."""
EXAMPLES = 5
"""Crash examples kept per parser (for the report and the tests' failure messages)."""


class GarbageAccepted(AssertionError):
    """A target's oracle: the parser took an input as valid that is not (or lost one that is)."""


class Watchdog:
    """One thread that ends the process when an input has run for `limit_s` (a real hang).

    Arming costs one attribute write per input (faulthandler's own timer starts a thread per call).
    """

    def __init__(self, limit_s: float = 60.0) -> None:
        self.limit_s = limit_s
        self.started: float | None = None
        self.what = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="fuzz watchdog", daemon=True)

    def __enter__(self) -> Watchdog:
        self._thread.start()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join()

    def _watch(self) -> None:
        while not self._stop.wait(min(1.0, self.limit_s / 4)):
            started = self.started
            if started is not None and time.perf_counter() - started > self.limit_s:
                print(f"fuzz watchdog: one input of {self.what} ran for more than {self.limit_s:g} s; "
                      "stacks follow", file=sys.stderr, flush=True)
                faulthandler.dump_traceback(all_threads=True)
                os._exit(3)


@dataclass
class Tally:
    """Counts of one parser's fuzz run (see the module docstring); `reasons` counts rejections by error type."""

    name: str
    watchdog: Watchdog | None = None
    inputs: int = 0
    rejected: int = 0
    accepted: int = 0
    crashes: int = 0
    hangs: int = 0
    stalls: int = 0
    max_s: float = 0.0
    max_cpu_s: float = 0.0
    seconds: float = 0.0
    reasons: dict[str, int] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)

    def feed(self, parse: Callable[[], bool], documented: tuple[type[BaseException], ...], what: object) -> None:
        """Run one input's `parse` and count its outcome; `what` describes the input in a crash example."""
        start, cpu = time.perf_counter(), time.thread_time()
        if self.watchdog is not None:
            self.watchdog.what, self.watchdog.started = self.name, start
        try:
            accepted = parse()
        except documented as exc:
            self.rejected += 1
            name = type(exc).__name__
            self.reasons[name] = self.reasons.get(name, 0) + 1
        except Exception as exc:  # a crash, or the oracle's GarbageAccepted: kept as an example
            self.crash(f"{type(exc).__name__}: {exc}", what)
        else:
            if accepted:
                self.accepted += 1
            else:
                self.rejected += 1
        finally:
            elapsed, cpu = time.perf_counter() - start, time.thread_time() - cpu
            if self.watchdog is not None:
                self.watchdog.started = None
            self.inputs += 1
            self.seconds += elapsed
            self.max_s = max(self.max_s, elapsed)
            self.max_cpu_s = max(self.max_cpu_s, cpu)
            if elapsed > HANG_S and (cpu > HANG_S / 2 or elapsed > STALL_S):
                self.hangs += 1
                self._example(f"hang: {elapsed:.2f} s ({cpu:.2f} s of CPU)", what)
            elif elapsed > HANG_S:
                self.stalls += 1
                self._example(f"stall: {elapsed:.2f} s ({cpu * 1e3:.1f} ms of CPU)", what)

    def crash(self, why: str, what: object) -> None:
        """Count a crash found outside `feed` (a failure seen only later, e.g. a dead receive thread)."""
        self.crashes += 1
        self._example(why, what)

    def _example(self, why: str, what: object) -> None:
        if len(self.examples) < EXAMPLES:
            text = what.hex() if isinstance(what, bytes | bytearray) else repr(what)
            self.examples.append(f"{why} <- {text[:400]}")

    def figures(self) -> dict[str, float]:
        """`<name>.inputs`, `.rejected`, `.accepted`, `.crashes`, `.hangs`, `.stalls`, `.max_ms` (wall),
        `.max_cpu_ms` and `.seconds` (the inputs' wall time, summed)."""
        n = self.name
        return {f"{n}.inputs": float(self.inputs), f"{n}.rejected": float(self.rejected),
                f"{n}.accepted": float(self.accepted), f"{n}.crashes": float(self.crashes),
                f"{n}.hangs": float(self.hangs), f"{n}.stalls": float(self.stalls), f"{n}.max_ms": self.max_s * 1e3,
                f"{n}.max_cpu_ms": self.max_cpu_s * 1e3, f"{n}.seconds": self.seconds}

    def __str__(self) -> str:
        head = (f"{self.name}: {self.inputs} inputs, {self.rejected} rejected, {self.accepted} accepted, "
                f"{self.crashes} crashes, {self.hangs} hangs ({self.stalls} stalls), slowest {self.max_s * 1e3:.1f} "
                f"ms ({self.max_cpu_s * 1e3:.1f} ms of CPU)")
        return "\n  ".join([head, *self.examples])
