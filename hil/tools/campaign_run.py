"""One run of `hil campaign`: what it is given (`Run`), what comes back (`Outcome`), and the call in between.

A runner is any function `runner(run: Run) -> dict` returning the run's summary (what `hil run
--summary` writes, `RunResult.summary()`); the default one is `hil.tools.campaign_bench:run_one`, the
real lockstep `hil run` path. A runner is named by a "module:function" string (or given as a
module-level function) so that a worker process or a Ray task imports it itself. `execute` turns one
call into an `Outcome`: the summary, or the one-line error of whatever the runner raised.

This module imports nothing heavy: a worker that imports it has not yet paid for the bench.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any

from hil.run.config_files import BenchConfigError

DEFAULT_RUNNER = "hil.tools.campaign_bench:run_one"
"""The real run: `hil run SCENARIO --bench BENCH --seed SEED [--faults PLAN]` in lockstep."""

Runner = Callable[["Run"], dict[str, Any]]
RunnerRef = str | Runner


class CampaignError(BenchConfigError):
    """Bad input to a campaign (a seed list, a directory of another campaign, a runner that cannot be
    loaded, Ray missing): one line, exit code 2."""


@dataclass(frozen=True)
class Run:
    """One run of the campaign: its seed and fault plan, the files it reads, where it records (MCAP)."""

    seed: int
    fault: str
    scenario: str
    bench: str | None
    plan: str | None
    recording: str
    alone: bool = True
    """The only bench on its machine while it runs (a campaign of one worker here): it may pin its control CPU
    (hil/run/control_cpu.py). Benches side by side leave the CPUs to the scheduler: with 2 workers on 2 CPUs,
    one worker pinned measured 2,079 runs an hour against 2,453 with none."""

    @property
    def key(self) -> tuple[str, int]:
        """(fault, seed): a run's identity within its campaign."""
        return self.fault, self.seed


@dataclass
class Outcome:
    """What came back from one run: `summary` when the runner returned, else `status` ("crashed" or
    "hung") and `error`; `wall_time_s` is the runner call's (or, for a run that never returned, the time
    from its start to its end); `recording_bytes` is the recording when it was made elsewhere (Ray)."""

    summary: dict[str, Any] | None
    status: str = "done"
    error: str = ""
    wall_time_s: float = 0.0
    recording_bytes: bytes | None = None


def resolve_runner(ref: RunnerRef) -> Runner:
    """The runner a "module:function" string names (or `ref` itself when it is a function)."""
    if callable(ref):
        return ref
    module_name, sep, name = str(ref).partition(":")
    if not sep or not module_name or not name:
        raise CampaignError(f"runner {ref!r}: expected 'module:function'")
    try:
        function = getattr(import_module(module_name), name)
    except (ImportError, AttributeError) as exc:
        raise CampaignError(f"runner {ref!r}: cannot be loaded ({type(exc).__name__}: {exc})") from None
    if not callable(function):
        raise CampaignError(f"runner {ref!r}: not a function")
    return function


def runner_name(ref: RunnerRef) -> str:
    """The "module:function" name of a runner (what the campaign manifest records)."""
    if callable(ref):
        return f"{ref.__module__}:{ref.__qualname__}"
    return str(ref)


def error_line(exc: BaseException) -> str:
    """`Type: message [file:line in function]`: the exception and where it was raised, on one line."""
    text = " ".join("".join(traceback.format_exception_only(type(exc), exc)).split())
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        last = frames[-1]
        text += f" [{Path(last.filename).name}:{last.lineno} in {last.name}]"
    return text


def execute(runner: Runner, run: Run) -> Outcome:
    """Call the runner on one run; whatever it raises (KeyboardInterrupt and SystemExit included: a
    worker never gets a Ctrl-C of its own) becomes a crashed outcome with the error's line."""
    start = time.perf_counter()
    try:
        summary = runner(run)
    except BaseException as exc:  # the run's failure is data; the worker goes on
        return Outcome(None, "crashed", error_line(exc), time.perf_counter() - start)
    if not isinstance(summary, dict):
        return Outcome(None, "crashed", f"runner returned {type(summary).__name__}, not a summary dict",
                       time.perf_counter() - start)
    return Outcome(summary, "done", "", time.perf_counter() - start)
