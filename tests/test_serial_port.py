"""`open_serial`: a scheduling pause during a write is not an unplugged device."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import pytest
import serial
import serial.serialutil

from drivers.serial_port import MIN_WRITE_TIMEOUT_S, open_serial

#: one scheduling or GIL pause [s], as long as a garbage collection or a compressed chunk
PAUSE_S = 0.15


@pytest.fixture
def pty() -> Iterator[tuple[int, str]]:
    """A real pseudo-terminal: (master fd, slave path)."""
    master, slave = os.openpty()
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(slave)
        os.close(master)


@pytest.fixture
def paused_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """pyserial's timeout clock sees a PAUSE_S pause between any two of its readings.

    A real pause (another thread holding the GIL) happens only when the scheduler says so, which
    made the test depend on the machine's load; this one happens every time. The port, the pty
    and pyserial's write are real.
    """
    pauses = iter(range(1_000_000))
    start = time.monotonic()
    monkeypatch.setattr(serial.serialutil.Timeout, "TIME",
                        staticmethod(lambda: start + PAUSE_S * next(pauses)))


def _write_sixteen_bytes(port: serial.SerialBase, master: int) -> None:
    port.write(b"\x7e" * 16)
    assert os.read(master, 64) == b"\x7e" * 16  # every byte arrived


def test_a_pause_during_a_write_is_not_a_write_timeout(pty: tuple[int, str],
                                                        paused_clock: None) -> None:
    master, path = pty
    raw = serial.serial_for_url(path, baudrate=1_000_000, timeout=0.05, write_timeout=0.05)
    with pytest.raises(serial.SerialTimeoutException, match="Write timeout"):  # the pitfall itself
        raw.write(b"\x7e" * 16)
    raw.close()
    assert os.read(master, 64) == b"\x7e" * 16  # the "timed out" write had gone out all the same
    port = open_serial(path, 1_000_000, 0.05)
    assert port.timeout == 0.05 and port.write_timeout == MIN_WRITE_TIMEOUT_S
    for _ in range(3):
        _write_sixteen_bytes(port, master)  # the same pauses: no error
    port.close()
