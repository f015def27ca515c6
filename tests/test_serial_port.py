"""`open_serial`: a scheduling pause during a write is not an unplugged device."""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Iterator

import pytest
import serial

from drivers.serial_port import MIN_WRITE_TIMEOUT_S, open_serial


@pytest.fixture
def pty() -> Iterator[tuple[int, str]]:
    """A real pseudo-terminal: (master fd, slave path)."""
    master, slave = os.openpty()
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(slave)
        os.close(master)


def _write_while_the_gil_is_hogged(port: serial.SerialBase, master: int) -> None:
    """Short writes while another thread holds the GIL for 150 ms at a time (one in a few
    writes at least hands the GIL over; 20 writes make a pause all but certain).

    pyserial releases the GIL in os.write and checks its write timeout after getting it back; a
    50 ms timeout has then expired although the bytes went out.
    """
    previous = sys.getswitchinterval()
    sys.setswitchinterval(0.15)
    stop = threading.Event()

    def hog() -> None:
        while not stop.is_set():
            pass

    thread = threading.Thread(target=hog)
    thread.start()
    try:
        for _ in range(20):
            port.write(b"\x7e" * 16)
            assert os.read(master, 64) == b"\x7e" * 16  # every byte arrived
    finally:
        stop.set()
        thread.join()
        sys.setswitchinterval(previous)


def test_a_gil_pause_during_a_write_is_not_a_write_timeout(pty: tuple[int, str]) -> None:
    master, path = pty
    raw = serial.serial_for_url(path, baudrate=1_000_000, timeout=0.05, write_timeout=0.05)
    with pytest.raises(serial.SerialTimeoutException, match="Write timeout"):  # the pitfall itself
        _write_while_the_gil_is_hogged(raw, master)
    raw.close()
    assert os.read(master, 64) == b"\x7e" * 16  # the "timed out" write had gone out all the same
    port = open_serial(path, 1_000_000, 0.05)
    assert port.timeout == 0.05 and port.write_timeout == MIN_WRITE_TIMEOUT_S
    _write_while_the_gil_is_hogged(port, master)  # the same pauses: no error
    port.close()
