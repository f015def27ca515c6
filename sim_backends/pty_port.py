"""The device end of a pseudo-terminal, for emulators that serve a serial protocol.

A host opens :attr:`PtyPort.device_path` with pyserial exactly as it would open
``/dev/ttyUSB0``; the emulator reads and writes the master end. The slave fd is kept open
by the port itself so that the master never sees EIO while no host has the device open
(between two host sessions). :meth:`PtyPort.close` is a hang-up: the host's next read or
write raises ``serial.SerialException``, as when a USB cable is pulled.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
import tty

_WRITE_TIMEOUT_S = 0.05
"""How long a write waits for room in the pty buffer before dropping the rest."""


class PtyPort:
    """Device end of a raw-mode pseudo-terminal.

    Reads and writes never raise on a hung-up or closed port: a closed port reads ``b''``
    and drops writes, so a server thread survives an unplug. Reads, writes and close are
    serialised by locks, so :meth:`close` may be called from another thread without
    racing a read on a recycled fd number.
    """

    def __init__(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master: int = master
        self._slave: int = slave
        self._device_path: str = os.ttyname(slave)
        self._closed = False
        self._read_lock = threading.Lock()
        self._write_lock = threading.Lock()

    @property
    def device_path(self) -> str:
        """Path of the slave end (``/dev/pts/N``) that a host opens with pyserial."""
        return self._device_path

    @property
    def closed(self) -> bool:
        """True after :meth:`close` (the port is hung up)."""
        return self._closed

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        """Return up to ``max_bytes`` received bytes, or ``b''`` after ``timeout_s``.

        Returns ``b''`` (after sleeping the timeout, so a caller's loop cannot spin) when
        the port is closed or reports an error.
        """
        with self._read_lock:
            if self._closed:
                time.sleep(timeout_s)
                return b""
            try:
                try:  # what is there already (a device answering in line finds it so): no select
                    data = os.read(self._master, max_bytes)
                except BlockingIOError:
                    data = b""
                if data:
                    return data
                ready, _, _ = select.select([self._master], [], [], timeout_s)
                if not ready:
                    return b""
                return os.read(self._master, max_bytes)
            except BlockingIOError:
                return b""
            except (OSError, ValueError):
                time.sleep(timeout_s)
                return b""

    def write(self, data: bytes) -> None:
        """Send ``data`` to the host; bytes that find no room within 50 ms are dropped.

        Dropping (rather than blocking) is what a UART does when nobody listens: it keeps
        the server thread alive while no host has the device open.
        """
        with self._write_lock:
            if self._closed:
                return
            try:  # the common case: the pty buffer takes it all at once
                written = os.write(self._master, data)
            except OSError:
                written = 0  # no room (BlockingIOError), EINTR or worse: the loop below decides
            if written == len(data):
                return
            view = memoryview(data)[written:]
            deadline = time.monotonic() + _WRITE_TIMEOUT_S
            while view and not self._closed:
                try:
                    written = os.write(self._master, view)
                    view = view[written:]
                except BlockingIOError:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return
                    try:
                        select.select([], [self._master], [], remaining)
                    except (OSError, ValueError):
                        return
                except OSError as exc:
                    if exc.errno == errno.EINTR:
                        continue
                    return

    def close(self) -> None:
        """Hang up: close master and slave. Idempotent."""
        with self._read_lock, self._write_lock:
            if self._closed:
                return
            self._closed = True
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def __enter__(self) -> PtyPort:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
