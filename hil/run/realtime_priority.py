"""A real-time run's threads on the operating system's real-time scheduler, where it lets us.

On a loaded machine a control thread that sleeps to its period boundary wakes when the scheduler gets
round to it: milliseconds late, several times a second. Like ros2_control's real-time threads, a
real-time run asks Linux for `SCHED_FIFO` (a woken thread preempts every ordinary process) for the
whole process while it is assembled, so that an emulated device's server thread (sim_backends/pty_server.py)
knows to take its own priority. When the loop starts, the control thread goes above it
(`raise_control_thread`) and every other thread still at the run's priority, the camera grabbers, the
vision worker, the recorder and any native thread (OpenCV's), goes back to the normal scheduler
(`lower_worker_threads`): a worker on `SCHED_FIFO` keeps its CPU from the kernel's own workers while it
renders, detects or encodes, and one of those workers moves the bytes of a pty. At 100 Hz on this 2-core
machine that stalled the device exchange by 2-7 ms one period in 20, and overran 9 periods in 6,000;
with the workers on the normal scheduler (and the emulated cameras rendering in their own process,
hil/emulated/render_process.py), 3 in 9,000 (`hil bench bench_run`'s real-time part). The kernel's
real-time throttling (by default 95 % of each second) keeps a runaway loop from locking the machine.
Without the permission (no root, no CAP_SYS_NICE) or off Linux the run goes on at normal priority; the
run's start line says which it got.
The interpreter's switch interval is shortened for the run too (`switch_interval`), so that a thread
holding the interpreter lets the woken control thread have it within 0.2 ms.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

RT_PRIORITY = 5
"""The `SCHED_FIFO` priority (1-99) of a real-time run's process while it is assembled (every thread started
then inherits it): above every ordinary process, below an emulated device's server thread
(sim_backends/pty_server.py, 15), the control thread (20) and the kernel's own real-time threads (interrupt
threads run at 50). The threads still at it when the loop starts are workers (`lower_worker_threads`)."""
REALTIME_SWITCH_INTERVAL_S = 0.0002
"""The interpreter's thread switch interval [s] during a real-time run: how long the control thread, woken at
its period boundary, may wait for the interpreter while a camera, vision or device thread holds it (Python's
default, 5 ms, is half a 100 Hz period)."""
CONTROL_PRIORITY = 20
"""The control thread's, above its own workers': `SCHED_FIFO` threads of one priority do not preempt each
other, and a detection or a render takes milliseconds."""


@contextlib.contextmanager
def realtime_priority(priority: int = RT_PRIORITY) -> Iterator[str]:
    """Run the block (and every thread it starts) under `SCHED_FIFO` `priority` when allowed; yields what the
    process got ("SCHED_FIFO 5", or "normal priority (<why>)"), and restores the old policy after."""
    if not hasattr(os, "sched_setscheduler"):
        yield "normal priority (no real-time scheduler on this OS)"
        return
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        yield f"normal priority (SCHED_FIFO refused: {exc.strerror or exc}; run as root or grant CAP_SYS_NICE)"
        return
    try:
        yield f"SCHED_FIFO {priority}"
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, old_policy, old_param)


def raise_control_thread(priority: int = CONTROL_PRIORITY) -> bool:
    """Put the calling (control) thread above the run's other real-time threads; False when not allowed
    (the process is not on `SCHED_FIFO`, or the OS refuses)."""
    if not hasattr(os, "sched_setscheduler") or os.sched_getscheduler(0) != os.SCHED_FIFO:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        return False
    return True


def thread_ids() -> list[int]:
    """Every thread of this process, native ones too (Linux: /proc/self/task); empty where unknown."""
    try:
        return [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        return []


def lower_worker_threads(priority: int = RT_PRIORITY) -> int:
    """Move every thread of the process still on `SCHED_FIFO` `priority` (the run's workers: camera grabbers,
    vision, recorder, native library threads) to the normal scheduler; the control and device threads are
    above it and keep theirs. Returns how many threads moved (0 off Linux or without permission)."""
    if not hasattr(os, "sched_setscheduler"):
        return 0
    moved = 0
    for tid in thread_ids():
        try:
            if os.sched_getscheduler(tid) == os.SCHED_FIFO and os.sched_getparam(tid).sched_priority == priority:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                moved += 1
        except OSError:  # the thread ended meanwhile, or the OS refuses: it keeps what it had
            continue
    return moved


def lower_this_thread() -> None:
    """Put the calling thread on the normal scheduler if it is on `SCHED_FIFO` (a worker the control thread
    starts, which would otherwise inherit the control thread's priority)."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            if os.sched_getscheduler(0) == os.SCHED_FIFO:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def switch_interval(seconds: float) -> Iterator[None]:
    """`sys.setswitchinterval(seconds)` for the block, the old value after it."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)
