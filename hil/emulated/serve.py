"""`hil emulate`: serve an emulated device on a pseudo-terminal until a signal (`until_signal`)."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Protocol, TextIO

from sim_backends.pulse_card import FaultPlan, PulseCardEmulator


class _Served(Protocol):
    device_path: str

    def stop(self) -> None: ...

    def wait(self, timeout: float | None = None) -> bool: ...


@contextmanager
def until_signal() -> Iterator[threading.Event]:
    """While the block runs, SIGINT and SIGTERM set the yielded event instead of killing the process;
    the previous handlers are back afterwards. Every long-running `hil emulate` serves inside one."""
    stopped = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stopped.set()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopped
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _serve_device(emulator: _Served, banner: str, summary: Callable[[], str], out: TextIO) -> int:
    """Print the device line and ``banner``, serve until a signal (or the emulator ends), stop, print ``summary()``."""
    try:
        with until_signal() as stopped:
            # The first line is a contract for scripts: "device: PATH".
            print(f"device: {emulator.device_path}", file=out, flush=True)
            print(banner, file=out, flush=True)
            while not stopped.is_set() and not emulator.wait(0.1):
                pass
    finally:
        emulator.stop()
        print(summary(), file=out, flush=True)
    return 0


def serve_pulse_card(axes: int, mode: str, seed: int, corrupt: float = 0.0, drop: float = 0.0,
                     out: TextIO = sys.stdout) -> int:
    """Start the emulated pulse card, print its device path, serve until SIGINT/SIGTERM.

    `corrupt` and `drop` are per-frame probabilities of a flipped bit and of a lost frame,
    applied to both directions, so a host's retransmission can be exercised by hand.
    """
    plan = FaultPlan(seed=seed, corrupt_rx=corrupt, corrupt_tx=corrupt, drop_rx=drop, drop_tx=drop)
    emulator = PulseCardEmulator(n_axes=axes, mode=mode, faults=plan).start()

    def summary() -> str:
        st = emulator.stats
        return (f"pulse-card emulator stopped: {st.rx_frames} frames received, {st.replies_sent} replies, "
                f"{st.crc_errors} CRC errors, {st.duplicates} duplicates, "
                f"{st.dropped_rx + st.dropped_tx} dropped and {st.corrupted_rx + st.corrupted_tx} corrupted by "
                "injection")

    return _serve_device(emulator, f"pulse-card emulator, {axes} axes, {mode} mode; Ctrl-C stops it",
                               summary, out)


def serve_dynamixel(ids: Sequence[int], mode: str, seed: int, corrupt: float = 0.0, drop: float = 0.0,
                    out: TextIO = sys.stdout) -> int:
    """Start an emulated Dynamixel bus of XM430-W350 servos, print its device path, serve until a signal.

    `corrupt` and `drop` are per-packet probabilities (instruction and status packets alike) of a
    flipped bit and of a lost packet; the servos come up at 1 Mbit/s, IDs `ids`, factory defaults.
    """
    from sim_backends.dynamixel import DynamixelBusEmulator, DynamixelFaultPlan, ServoSpec

    plan = DynamixelFaultPlan(seed=seed, corrupt_rx=corrupt, corrupt_tx=corrupt, drop_rx=drop, drop_tx=drop)
    emulator = DynamixelBusEmulator([ServoSpec(i) for i in ids], mode=mode, faults=plan).start()
    listed = ", ".join(map(str, ids))

    def summary() -> str:
        st = emulator.stats
        return (f"dynamixel bus emulator stopped: {st.rx_packets} packets received, {st.replies_sent} status "
                f"packets, {st.crc_errors} CRC errors, {st.dropped_rx + st.dropped_tx} dropped and "
                f"{st.corrupted_rx + st.corrupted_tx} corrupted by injection")

    banner = (f"dynamixel bus emulator, {len(ids)} servos XM430-W350 (IDs {listed}), Protocol 2.0 at "
              f"{emulator.baudrate} bit/s, {mode} mode; Ctrl-C stops it")
    return _serve_device(emulator, banner, summary, out)
