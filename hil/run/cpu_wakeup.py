"""The CPUs kept from halting while a bench runs: the kernel's CPU latency request (PM QoS), held at 0.

An idle CPU halts, and waking a halted CPU costs far more than the work it is woken for. A run wakes CPUs
all the time: each pty hop of a device exchange is a kernel worker woken on a CPU that is often idle, and on
the wall clock the control thread sleeps to every period boundary. On this 2-core VM (haltpoll cpuidle) a
pty write, read, reply and read took 150 us one time in ten, and 12 us every time with the CPUs held
awake; the default lockstep run went from about 13x to about 16.5x real time (README, "Speed").

Linux's interface for it is the PM QoS CPU latency request (Documentation/power/pm_qos_interface.rst): a
process that writes a 32-bit bound [us] to /dev/cpu_dma_latency holds it for as long as the file stays
open, and the kernel drops it when the file is closed, so a crashed run leaves nothing behind; `cyclictest`
holds 0 the same way. Idle CPUs then poll instead of halting (more power drawn, for the run only). Writing
needs root (or write access to the device, a udev rule); without it the run goes on as before and its start
line says why. A bench file turns it off with `[bench] hold_cpu_wakeup = false`.
"""

from __future__ import annotations

import contextlib
import os
import struct
from collections.abc import Iterator

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
"""The kernel's CPU latency request device (a 32-bit native-endian bound [us], held while open)."""
_BOUND = struct.Struct("=i")


@contextlib.contextmanager
def cpu_wakeup_held(max_latency_us: int = 0, device: str = CPU_LATENCY_DEVICE) -> Iterator[str]:
    """Hold the CPUs' wake-up latency at `max_latency_us` [us] for the block where the OS lets us; yields what
    the run got ("CPU wake-up held at 0 us", or "CPU wake-up not held (<why>)"). The request ends with
    the block (or the process)."""
    if max_latency_us < 0:
        raise ValueError(f"a CPU wake-up latency bound is at least 0 us, got {max_latency_us}")
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        yield f"CPU wake-up not held ({device}: {exc.strerror or exc}; run as root or grant write access)"
        return
    try:
        try:
            os.write(fd, _BOUND.pack(max_latency_us))
        except OSError as exc:
            yield f"CPU wake-up not held ({device}: {exc.strerror or exc})"
            return
        yield f"CPU wake-up held at {max_latency_us} us"
    finally:
        os.close(fd)


def current_cpu_latency_us(device: str = CPU_LATENCY_DEVICE) -> int | None:
    """The kernel's current CPU latency bound [us] (the strictest request held), None where unreadable."""
    try:
        with open(device, "rb") as f:
            data = f.read(_BOUND.size)
    except OSError:
        return None
    return _BOUND.unpack(data)[0] if len(data) == _BOUND.size else None
