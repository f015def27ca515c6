"""The control thread on a CPU of its own, with the kernel's unbound work beside it and the run's workers elsewhere.

Every pty hop of a device exchange is delivered by a kernel worker: a pty write queues the tty layer's
flip-buffer work on the unbound workqueue, and a kworker, on whichever CPU the scheduler picks, moves the
bytes to the reader and wakes it. When that kworker lands on the CPU where the recorder is encoding a JPEG,
it waits for it or preempts it, and the control thread's read waits with it: on this 2-core VM one
`os.read` of the exchange took 54-58 us with the recorder encoding and 6-7 us without.

So while a bench runs, the control thread is pinned to one CPU (the lowest the process may use that the
kernel lets unbound work run on), the kernel's unbound work is confined to that CPU
(`/sys/devices/virtual/workqueue/cpumask`, Documentation/core-api/workqueue.rst), and every other thread
of the process (the recorder's writer, camera grabbers, the vision worker, native library pools) is pinned
to the other CPUs. A pty hop then costs a switch on the control thread's own CPU while it waits for the
reply, and a frame's encoding never stands in its way: the lockstep run's driver stage went from about 280
to 165 us a period, about 18x to 20.5x real time (README, "Speed"). It is the split `tuned`'s realtime
profile makes for a whole machine, held here for one run only.

The cpumask is a machine-wide setting that outlives the process, so it is handled with care:
- one bench at a time holds it: an exclusive `flock` on a lock file (`CONTROL_CPU_LOCK`); a second bench on
  the machine (a campaign's other worker) runs unpinned, and its start line says so;
- the lock file keeps the mask found before it was changed until it is restored, so a run killed before it
  could restore it (SIGKILL, a power cut of the process) is undone by the next run that takes the lock;
- the threads' own affinities are restored at the end of the block (pytest runs many benches in one process).

Only the lockstep clock does this. On the wall clock the control thread is on `SCHED_FIFO`
(hil/run/realtime_priority.py), and while it runs it would keep the kernel's unbound work off the one CPU
that work may use: the 100 Hz loop measured a longest period late by 99 ms and 8.3 ms pinned, against
2.6 ms and 1.1 ms unpinned (p99 the same, 0.23-0.28 ms).

Writing the cpumask needs root; without it, on one CPU, or off Linux, the run goes on unpinned and its start
line says why. `[bench] pin_control_cpu = false` turns it off.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from hil.run.realtime_priority import thread_ids

WORKQUEUE_CPUMASK = "/sys/devices/virtual/workqueue/cpumask"
"""The CPUs the kernel's unbound workqueues may run on (a hex bitmap in 32-bit groups, "3" or "ff,ffffffff")."""
CONTROL_CPU_LOCK = "/run/lock/hil-control-cpu.lock" if os.path.isdir("/run/lock") else \
    os.path.join(tempfile.gettempdir(), "hil-control-cpu.lock")
"""Held (flock) by the one run that pinned the control thread; holds the cpumask to restore while it is changed."""


def parse_cpumask(text: str) -> set[int]:
    """The CPUs of a kernel cpumask bitmap ("3", "00000001,00000003"); ValueError if it is not one."""
    try:
        bits = int(text.strip().replace(",", ""), 16)
    except ValueError:
        raise ValueError(f"not a CPU bitmap: {text.strip()!r}") from None
    return {cpu for cpu in range(bits.bit_length()) if bits >> cpu & 1}


def format_cpumask(cpus: set[int]) -> str:
    """The kernel's bitmap for `cpus`: hex in 32-bit groups, most significant first, comma separated."""
    bits = sum(1 << cpu for cpu in cpus)
    groups = []
    while True:
        groups.append(bits & 0xFFFFFFFF)
        bits >>= 32
        if not bits:
            break
    return ",".join([f"{groups[-1]:x}"] + [f"{g:08x}" for g in reversed(groups[:-1])])


@contextlib.contextmanager
def control_cpu_pinned(cpumask: str = WORKQUEUE_CPUMASK, lock: str = CONTROL_CPU_LOCK) -> Iterator[str]:
    """Pin the calling (control) thread and the kernel's unbound work to one CPU and the process's other threads
    to the rest, for the block, where the OS lets us; yields what the run got ("control on CPU 0 with the
    kernel's unbound work, workers on CPU 1", or "control CPU not pinned (<why>)"). Threads started inside
    the block inherit the control CPU: enter it once the run's workers are running."""
    if not hasattr(os, "sched_setaffinity"):
        yield "control CPU not pinned (no CPU affinity on this OS)"
        return
    mine = os.sched_getaffinity(0)
    try:
        found = Path(cpumask).read_text()
        allowed = parse_cpumask(found)
    except (OSError, ValueError) as exc:
        yield f"control CPU not pinned ({cpumask}: {getattr(exc, 'strerror', None) or exc})"
        return
    candidates = sorted(mine & allowed)
    if len(mine) < 2 or not candidates:
        yield f"control CPU not pinned (the run may use CPU {_cpus(mine)} and unbound work CPU {_cpus(allowed)})"
        return
    if not os.access(cpumask, os.W_OK):  # before the lock file: the reason a user without root needs to read
        yield f"control CPU not pinned ({cpumask}: Permission denied; run as root)"
        return
    control = candidates[0]
    workers = mine - {control}
    try:
        held = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        yield f"control CPU not pinned ({lock}: {exc.strerror or exc})"
        return
    try:
        try:
            fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield f"control CPU not pinned (another bench holds it: {lock})"
            return
        left = _left_by_a_killed_run(held)
        original = left or found.strip()  # a run killed while it held the mask left the mask it found
        _keep(held, original)
        try:
            Path(cpumask).write_text(format_cpumask({control}))
        except OSError as exc:  # nothing was changed: only a killed run's mask stays for the next run
            if not left:
                os.ftruncate(held, 0)
            yield f"control CPU not pinned ({cpumask}: {exc.strerror or exc}; run as root)"
            return
        try:
            with _threads_placed(control, workers):
                yield f"control on CPU {control} with the kernel's unbound work, workers on CPU {_cpus(workers)}"
        finally:
            _restore(cpumask, original, held)
    finally:
        os.close(held)  # ends the flock


def _left_by_a_killed_run(held: int) -> str:
    """The mask a run killed while it held the lock could not give back ("" when none, or not a mask)."""
    left = os.pread(held, 4096, 0).decode(errors="replace").strip()
    try:
        return left if left and parse_cpumask(left) else ""
    except ValueError:
        return ""


def _keep(held: int, mask: str) -> None:
    """Write the mask to restore into the lock file, durably, before the kernel's mask is changed."""
    os.ftruncate(held, 0)
    os.pwrite(held, (mask + "\n").encode(), 0)
    os.fsync(held)


def _restore(cpumask: str, original: str, held: int) -> None:
    """Give the kernel back the mask found, then forget it (a refused write keeps it for the next run)."""
    try:
        Path(cpumask).write_text(original)
    except OSError:
        return
    os.ftruncate(held, 0)


@contextlib.contextmanager
def _threads_placed(control: int, workers: set[int]) -> Iterator[None]:
    """The calling thread on `control`, every other thread of the process on `workers`; after, each thread's old
    affinity back, and the caller's to the threads started meanwhile that still run (they inherited the control
    CPU: a native pool created lazily in the run would otherwise keep it for the life of the process)."""
    me = threading.get_native_id()
    mine = os.sched_getaffinity(0)
    old: dict[int, set[int]] = {}
    for tid in thread_ids():
        try:
            old[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, {control} if tid == me else workers)
        except OSError:
            old.pop(tid, None)
    try:
        yield
    finally:
        for tid in thread_ids():
            with contextlib.suppress(OSError):  # a thread that ended meanwhile
                os.sched_setaffinity(tid, old.get(tid, mine))


def _cpus(cpus: set[int]) -> str:
    """CPUs as the kernel lists them: "1", "1-3", "0,2-3"."""
    runs: list[list[int]] = []
    for cpu in sorted(cpus):
        if runs and runs[-1][-1] == cpu - 1:
            runs[-1].append(cpu)
        else:
            runs.append([cpu])
    return ",".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs) or "none"
