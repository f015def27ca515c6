"""Open a serial device named by a path or a pyserial URL (spy://, socket://, loop://)."""

from __future__ import annotations

import serial

from drivers.errors import DeviceDisconnected


def open_serial(device: str, baudrate: int, timeout: float) -> serial.SerialBase:
    """Open `device` at `baudrate` with a read timeout [s]; a clear error if it is absent.

    `serial_for_url` takes plain device paths too, so `/dev/ttyUSB0`, a pty slave path and
    `spy:///dev/ttyUSB0?file=trace.txt` (a hex trace of every byte) all work unchanged.
    """
    try:
        return serial.serial_for_url(device, baudrate=baudrate, timeout=timeout, write_timeout=timeout)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise DeviceDisconnected(device, f"cannot open serial port: {exc}") from exc
