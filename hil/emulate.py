"""`hil emulate`: serve an emulated device on a pseudo-terminal until interrupted."""

from __future__ import annotations

import signal
import sys
from typing import TextIO

from sim_backends.pulse_card import PulseCardEmulator


def serve_pulse_card(axes: int, mode: str, seed: int, out: TextIO = sys.stdout) -> int:
    """Start the emulated pulse card, print its device path, serve until SIGINT/SIGTERM."""
    emulator = PulseCardEmulator(n_axes=axes, mode=mode, seed=seed).start()

    def _stop(signum: int, frame: object) -> None:
        emulator.stop()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        # The first line is a contract for scripts: "device: PATH".
        print(f"device: {emulator.device_path}", file=out)
        print(f"pulse-card emulator, {axes} axes, {mode} mode; Ctrl-C stops it", file=out, flush=True)
        emulator.wait()
    finally:
        emulator.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
        print("pulse-card emulator stopped", file=out, flush=True)
    return 0
