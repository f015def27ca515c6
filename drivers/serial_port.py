"""Open a serial device named by a path or a pyserial URL (spy://, socket://, loop://)."""

from __future__ import annotations

import serial

from drivers.errors import DeviceDisconnected

#: the least write timeout [s]: see `open_serial`
MIN_WRITE_TIMEOUT_S = 0.5


def open_serial(device: str, baudrate: int, timeout: float) -> serial.SerialBase:
    """Open `device` at `baudrate` with a read timeout [s]; a clear error if it is absent.

    `serial_for_url` takes plain device paths too, so `/dev/ttyUSB0`, a pty slave path and
    `spy:///dev/ttyUSB0?file=trace.txt` (a hex trace of every byte) all work unchanged.

    The write timeout is at least MIN_WRITE_TIMEOUT_S, not the read timeout: pyserial (POSIX)
    raises "Write timeout" when its clock has run out by the time `os.write` returns, even
    though the bytes went out, so a 50 ms scheduling or GIL pause (a chunk being compressed, a
    garbage collection) was reported as an unplugged card. A write that really cannot go out
    (a stuck USB adapter) still fails within that bound; a vanished device fails at once.
    """
    try:
        return serial.serial_for_url(device, baudrate=baudrate, timeout=timeout,
                                     write_timeout=max(timeout, MIN_WRITE_TIMEOUT_S))
    except (serial.SerialException, OSError, ValueError) as exc:
        raise DeviceDisconnected(device, f"cannot open serial port: {exc}") from exc
