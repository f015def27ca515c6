"""pyserial URL handler `fuzz://NAME`: a serial port whose far end is an in-memory device.

`register(name, device)` makes `serial.serial_for_url("fuzz://NAME")` (so any driver given that
device string) open a port whose every write goes to `device(data)` and whose reads return what
it answered, at once: no thread, no pty, no clock, so a driver fuzz is deterministic and a reply
that never comes costs only the driver's own reply deadline. pyserial finds this module through
`serial.protocol_handler_packages`, its documented way to add URL schemes.
"""

from __future__ import annotations

from collections.abc import Callable

import serial

SCHEME = "fuzz://"
_DEVICES: dict[str, Callable[[bytes], bytes]] = {}


def register(name: str, device: Callable[[bytes], bytes]) -> str:
    """Serve `device` (written bytes in, reply bytes out) at `fuzz://NAME`; returns that URL."""
    if __package__ not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(__package__)
    _DEVICES[name] = device
    return SCHEME + name


def unregister(name: str) -> None:
    """Forget `fuzz://NAME` (ports already open keep their device)."""
    _DEVICES.pop(name, None)


class Serial(serial.SerialBase):
    """The port of a `fuzz://` URL (pyserial instantiates it; see `register`)."""

    def open(self) -> None:
        """Attach to the registered device; SerialException if there is none."""
        name = str(self.portstr).removeprefix(SCHEME)
        device = _DEVICES.get(name)
        if device is None:
            raise serial.SerialException(f"no fuzz device registered as {name!r}")
        self._device = device
        self._rx = bytearray()
        self.is_open = True

    def close(self) -> None:
        """Detach."""
        self.is_open = False

    def _reconfigure_port(self, force_update: bool = False) -> None:
        """Nothing to configure in memory."""

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """Hand `data` to the device; its answer becomes readable at once."""
        if not self.is_open:
            raise serial.PortNotOpenError()
        raw = bytes(data)
        self._rx += self._device(raw)
        return len(raw)

    def read(self, size: int = 1) -> bytes:
        """Up to `size` of the bytes the device answered (none: returns at once)."""
        if not self.is_open:
            raise serial.PortNotOpenError()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    @property
    def in_waiting(self) -> int:
        """Bytes answered and not read yet."""
        return len(self._rx)

    def reset_input_buffer(self) -> None:
        """Drop what was not read."""
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is buffered on the way out."""
