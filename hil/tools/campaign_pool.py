"""The campaign's runs in persistent worker processes on this machine, each run under a wall-time limit.

Why worker processes at all: a run that segfaults or hangs in C code cannot be stopped from inside
its own process; in a child process it is killed (SIGKILL) and recorded. Why persistent ones: a new
Python process that imports the bench (`hil.tools.campaign_bench`: numpy, OpenCV, scikit-learn, the
drivers, MCAP) takes about 2.7 s before its first period here, against about 5 s for a whole
one-object run, so a process per run would spend a third of the campaign importing. Each worker
imports its runner once (then says "ready"), and runs one run at a time sent over its own pipe;
the parent knows which run each worker has and since when, waits on all the pipes and process
sentinels at once until the nearest deadline, and:

- records a run's outcome when its worker sends it;
- when a worker's run passes its deadline (`timeout_s` after it was sent to a ready worker):
  kills the worker, records the run as hung, and starts a replacement;
- when a worker dies during a run (a segfault, os._exit, the OOM killer): records the run as
  crashed with the exit code or signal, and starts a replacement.

Workers are started with the "spawn" method (no inherited locks or threads), ignore SIGINT and
SIGTERM (Ctrl-C in a terminal reaches the whole process group; only the parent decides, and it
stops its workers with SIGKILL), and exit by themselves within half a second when the parent
is gone (killed with -9), so an orphan never writes over the resumed campaign's files. Their
output goes to one log file each (faulthandler prints a crash's traceback there).
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from hil.tools.campaign_run import CampaignError, Outcome, Run, RunnerRef, error_line, execute, resolve_runner

STARTUP_TIMEOUT_S = 300.0
"""A worker that has not imported its runner within this long is a broken set-up (CampaignError)."""
PARENT_POLL_S = 0.5


def _exit_with_parent() -> None:
    """A daemon thread that ends this process when its parent is gone (reparented to another)."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(3)
            time.sleep(PARENT_POLL_S)

    threading.Thread(target=watch, name="campaign-parent-watch", daemon=True).start()


def _redirect_output(log_path: str) -> None:
    """This process's stdout and stderr (file descriptors 1 and 2 too) into the log file."""
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def worker_main(conn: Connection, runner_ref: RunnerRef, log_path: str) -> None:
    """A worker process: import the runner, say ready, then run each Run received until None or EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _exit_with_parent()
    _redirect_output(log_path)
    faulthandler.enable()
    try:
        runner = resolve_runner(runner_ref)
    except BaseException as exc:  # the parent says why and stops
        with contextlib.suppress(OSError):
            conn.send(("failed", error_line(exc)))
        return
    conn.send(("ready", os.getpid()))
    while True:
        try:
            run = conn.recv()
        except (EOFError, OSError):
            return
        if run is None:
            return
        print(f"campaign worker {os.getpid()}: fault {run.fault} seed {run.seed}", flush=True)
        outcome = execute(runner, run)
        try:
            conn.send(outcome)
        except OSError:
            return


def _death(exitcode: int | None) -> str:
    if exitcode is None:
        return "the worker process died"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"the worker process died ({name})"
    return f"the worker process died (exit code {exitcode})"


class _Worker:
    """One worker process, its pipe, and the run it is doing (if any) since when."""

    def __init__(self, ctx: Any, runner_ref: RunnerRef, log_dir: Path, number: int) -> None:
        self.conn, child = ctx.Pipe()
        self.log = log_dir / f"worker-{number}.log"
        self.proc = ctx.Process(target=worker_main, args=(child, runner_ref, str(self.log)),
                                name=f"campaign-worker-{number}", daemon=True)
        self.proc.start()
        child.close()
        self.spawned = time.monotonic()
        self.ready = False
        self.run: Run | None = None
        self.started = 0.0

    def send(self, run: Run) -> None:
        self.run, self.started = run, time.monotonic()
        self.conn.send(run)

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(10)
        self.conn.close()

    def stop(self) -> None:
        """Ask an idle worker to exit; kill it if it does not."""
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.proc.join(5)
        self.kill()


def execute_pool(runs: Sequence[Run], runner_ref: RunnerRef, workers: int, timeout_s: float,
                 on_outcome: Callable[[Run, Outcome], None], log_dir: Path) -> None:
    """Every run in `workers` worker processes; `on_outcome(run, outcome)` in this process as each ends.

    KeyboardInterrupt (Ctrl-C, or SIGTERM turned into it by the CLI) kills the workers and propagates;
    the runs in progress are not recorded (they run again on resume).
    """
    if not runs:
        return
    ctx = get_context("spawn")
    pending = deque(runs)
    numbers = iter(range(1, 1 << 30))
    pool = [_Worker(ctx, runner_ref, log_dir, next(numbers)) for _ in range(max(1, min(workers, len(runs))))]
    clean = False
    try:
        while pending or any(w.run is not None for w in pool):
            for w in pool:
                if w.ready and w.run is None and pending:
                    run = pending.popleft()
                    try:
                        w.send(run)
                    except OSError:  # it died idle: the run goes back, the worker is replaced below
                        w.run = None
                        pending.appendleft(run)
            now = time.monotonic()
            deadlines = [w.started + timeout_s if w.run is not None else w.spawned + STARTUP_TIMEOUT_S
                         for w in pool if w.run is not None or not w.ready]
            wait_s = None if not deadlines else max(0.0, min(deadlines) - now)
            wait([w.conn for w in pool] + [w.proc.sentinel for w in pool], timeout=wait_s)
            for i, w in enumerate(pool):
                replace = _service(w, timeout_s, on_outcome)
                if replace:
                    w.kill()
                    pool[i] = _Worker(ctx, runner_ref, log_dir, next(numbers))
        clean = True
    finally:
        for w in pool:
            w.stop() if clean else w.kill()


def _service(w: _Worker, timeout_s: float, on_outcome: Callable[[Run, Outcome], None]) -> bool:
    """Handle what one worker has to say (a message, its death, its deadline); True when it must be replaced."""
    dead = False
    while not dead:
        try:
            if not w.conn.poll():
                break
            message = w.conn.recv()
        except (EOFError, OSError):
            dead = True
            break
        if isinstance(message, Outcome) and w.run is not None:
            run, w.run = w.run, None
            on_outcome(run, message)
        elif isinstance(message, tuple) and message[0] == "ready":
            w.ready = True
        elif isinstance(message, tuple) and message[0] == "failed":
            raise CampaignError(f"a campaign worker cannot load its runner: {message[1]}")
    dead = dead or not w.proc.is_alive()
    now = time.monotonic()
    if dead:
        w.proc.join(5)
        death = f"{_death(w.proc.exitcode)}; its output: {w.log}"
        if w.run is None and not w.ready:
            raise CampaignError(f"a campaign worker died while starting: {death}")
        if w.run is not None:
            run, w.run = w.run, None
            on_outcome(run, Outcome(None, "crashed", death, now - w.started))
        return True
    if w.run is not None and now - w.started > timeout_s:
        run, w.run = w.run, None
        w.kill()
        on_outcome(run, Outcome(None, "hung", f"no result within {timeout_s:g} s: the run was killed",
                                now - w.started))
        return True
    if not w.ready and now - w.spawned > STARTUP_TIMEOUT_S:
        raise CampaignError(f"a campaign worker did not start within {STARTUP_TIMEOUT_S:g} s; its output: {w.log}")
    return False
