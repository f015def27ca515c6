"""`hil emulate`: serve an emulated device on a pseudo-terminal until interrupted."""

from __future__ import annotations

import signal
import sys
from typing import TextIO

from sim_backends.pulse_card import FaultPlan, PulseCardEmulator


def serve_pulse_card(axes: int, mode: str, seed: int, corrupt: float = 0.0, drop: float = 0.0,
                     out: TextIO = sys.stdout) -> int:
    """Start the emulated pulse card, print its device path, serve until SIGINT/SIGTERM.

    `corrupt` and `drop` are per-frame probabilities of a flipped bit and of a lost frame,
    applied to both directions, so a host's retransmission can be exercised by hand.
    """
    plan = FaultPlan(seed=seed, corrupt_rx=corrupt, corrupt_tx=corrupt, drop_rx=drop, drop_tx=drop)
    emulator = PulseCardEmulator(n_axes=axes, mode=mode, faults=plan).start()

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
        st = emulator.stats
        print(f"pulse-card emulator stopped: {st.rx_frames} frames received, {st.replies_sent} replies, "
              f"{st.crc_errors} CRC errors, {st.duplicates} duplicates, "
              f"{st.dropped_rx + st.dropped_tx} dropped and {st.corrupted_rx + st.corrupted_tx} corrupted by "
              "injection", file=out, flush=True)
    return 0
