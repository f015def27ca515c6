"""The campaign's runs as Ray tasks: on an existing cluster (`--ray ADDRESS`) or a local Ray started here.

Each run is one task (`num_cpus=1`, `max_retries=0`: a run that killed its worker is a crashed
row, not a silent retry). The task records into a temporary directory of the node it lands on and
returns the `Outcome` with the recording's bytes; the driver (this process) writes the recording,
the summary (its `recording` key set to the driver-side path) and the row, exactly as for the local
pool. So DIR need not be shared with the cluster's nodes; only the package must be importable there
(on a local Ray started here, the workers get this process's import path as PYTHONPATH).

The task is a streaming generator of two items: a start marker once it has imported its runner,
then the outcome. The deadline of a run is `timeout_s` from its start marker, so neither the
queueing nor a fresh worker process's imports (about 3 s here, after a cancel killed the last
one) count against it; past it, `ray.cancel(force=True)` kills the task's worker (a hung row). A
generator that ends without its outcome lost its worker (a crashed row). At most `workers` tasks
are in flight (default: the cluster's CPUs); one that has not started within START_LIMIT_S is
cancelled as hung too.

Ray is imported here only, when asked for: without it, `CampaignError` says what to install.
"""

from __future__ import annotations

import os
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hil.tools.campaign_run import CampaignError, Outcome, Run, RunnerRef, error_line, execute, resolve_runner

LOCAL = "local"
"""`ray_address` for a local Ray started (and shut down) by the campaign: `ray.init(num_cpus=workers)`."""
MISSING = "Ray is not installed: pip install 'visual-servo-hil[ray]'"
CONNECT_TIMEOUT_S = 5.0
START_LIMIT_S = 300.0
"""A task that has not started this long after its submission is cancelled (a hung row)."""


def import_ray() -> Any:
    """The ray module, or CampaignError with the install line."""
    try:
        import ray
    except ImportError:
        raise CampaignError(MISSING) from None
    return ray


def ray_task(runner_ref: RunnerRef, run: Run) -> Iterator[Any]:
    """One run inside a Ray worker: yields its worker's pid once the runner is imported (the run starts),
    then the `Outcome`, recorded into a temporary directory and returned with the recording's bytes."""
    try:
        runner = resolve_runner(runner_ref)
    except CampaignError as exc:
        yield os.getpid()
        yield Outcome(None, "crashed", str(exc))
        return
    yield os.getpid()
    with tempfile.TemporaryDirectory(prefix="hil-campaign-") as tmp:
        local = replace(run, recording=str(Path(tmp) / Path(run.recording).name))
        outcome = execute(runner, local)
        path = Path(local.recording)
        outcome.recording_bytes = path.read_bytes() if path.exists() else None
    yield outcome


def connect(ray: Any, address: str, workers: int | None) -> bool:
    """Start a local Ray (`address` LOCAL: `workers` CPUs, no dashboard, this process's import path as the
    workers' PYTHONPATH) or connect to the cluster at `address`, unless this process already did (that
    Ray is used as it is); True when a local Ray was started here (the caller shuts it down)."""
    if ray.is_initialized():
        return False
    if address == LOCAL:
        path = os.pathsep.join(p for p in sys.path if p and Path(p).is_absolute())
        ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": path}})
        return True
    why = unreachable(address)
    if why:
        raise CampaignError(f"--ray {address}: cannot connect ({why})")
    try:
        ray.init(address=address, log_to_driver=False)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise CampaignError(f"--ray {address}: cannot connect ({exc})") from None
    return False


def unreachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> str:
    """Why a "host:port" (or "ray://host:port") address takes no TCP connection within `timeout_s`; "" when it
    does, or for another form ("auto"). `ray.init` would otherwise retry an unreachable one for minutes."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return ""
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return ""
    except OSError as exc:
        return exc.strerror or type(exc).__name__


def execute_ray(runs: Sequence[Run], runner_ref: RunnerRef, workers: int | None, timeout_s: float,
                on_outcome: Callable[[Run, Outcome], None], address: str = LOCAL) -> None:
    """Every run as a Ray task, `workers` in flight (None: the cluster's CPUs); `on_outcome` here as each ends.

    KeyboardInterrupt cancels the tasks in flight and propagates; a local Ray started here is shut down, one
    this process had already initialized is left running.
    """
    if not runs:
        return
    ray = import_ray()
    started = connect(ray, address, workers)
    try:
        slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        task = ray.remote(num_cpus=1, max_retries=0, num_returns="streaming")(ray_task)
        _drive(ray, task, runs, runner_ref, max(1, min(slots, len(runs))), timeout_s, on_outcome)
    finally:
        if started:
            ray.shutdown()


@dataclass
class _Flight:
    """A task in flight: its run, when it was submitted and when it started (its start marker came)."""

    run: Run
    submitted: float
    started: float | None = None

    def deadline(self, timeout_s: float) -> float:
        return self.submitted + START_LIMIT_S if self.started is None else self.started + timeout_s


def _drive(ray: Any, task: Any, runs: Sequence[Run], runner_ref: RunnerRef, slots: int, timeout_s: float,
           on_outcome: Callable[[Run, Outcome], None]) -> None:
    """Keep `slots` tasks in flight; each task's items, deadlines and end as in the module docstring."""
    pending = list(reversed(runs))
    flight: dict[Any, _Flight] = {}
    try:
        while pending or flight:
            while pending and len(flight) < slots:
                run = pending.pop()
                flight[task.remote(runner_ref, run)] = _Flight(run, time.monotonic())
            nearest = min(f.deadline(timeout_s) for f in flight.values())
            ready, _ = ray.wait(list(flight), num_returns=1, timeout=max(0.0, nearest - time.monotonic()))
            for generator in ready:
                _next_item(ray, generator, flight, on_outcome)
            now = time.monotonic()
            for generator, f in list(flight.items()):
                if now > f.deadline(timeout_s):
                    ray.cancel(generator, force=True)
                    del flight[generator]
                    why = (f"no result within {timeout_s:g} s: the task was cancelled" if f.started is not None
                           else f"the task did not start within {START_LIMIT_S:g} s: cancelled")
                    on_outcome(f.run, Outcome(None, "hung", why, now - (f.started or f.submitted)))
    except BaseException:
        for generator in flight:
            ray.cancel(generator, force=True)
        raise


def _next_item(ray: Any, generator: Any, flight: dict[Any, _Flight],
               on_outcome: Callable[[Run, Outcome], None]) -> None:
    """Take a ready task's next item: its start marker, or its outcome (or its end without one: a crash)."""
    f = flight[generator]
    now = time.monotonic()
    error = ""
    try:
        item = ray.get(next(generator))
    except StopIteration:
        item = None
        error = "the Ray task's worker process died before the run's result"
    except Exception as exc:  # the worker died (WorkerCrashedError), or Ray's own failure
        item = None
        error = f"the Ray task failed: {error_line(exc)}"
    if f.started is None and item is not None and not isinstance(item, Outcome):
        f.started = now
        return
    del flight[generator]
    if not isinstance(item, Outcome):
        item = Outcome(None, "crashed", error if item is None else f"unexpected item from the task: {item!r}",
                       now - (f.started or f.submitted))
    on_outcome(f.run, item)
