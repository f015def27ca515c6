"""`lockstep:///dev/pts/N`: the pty slave of an emulated device that answers in the host's thread.

A POSIX serial port on the pty like any other (the same bytes through the kernel's tty layer, the same
timeouts), except that each write, once its bytes are out, lets the device read and answer them
(`PtyServer.answer`) before it returns: the reply is already on its way when the host starts reading.
A lockstep bench opens its card this way (sim_backends/pty_server.py says why).
"""

from __future__ import annotations

import errno
import os
from typing import Any

import serial
from serial.serialposix import Serial as PosixSerial
from serial.serialutil import to_bytes

from sim_backends.pty_server import INLINE_SCHEME, PtyServer, inline_server


class Serial(PosixSerial):
    """The pty slave behind a `lockstep://` URL, with its in-line device."""

    _server: PtyServer | None = None

    def open(self) -> None:
        """Open the pty slave the URL names; SerialException if no device answers in line there."""
        url = str(self._port)
        path = url[len(INLINE_SCHEME):] if url.lower().startswith(INLINE_SCHEME) else url
        server = inline_server(path)
        if server is None:
            raise serial.SerialException(f"{url}: no emulated device answers in line on {path}")
        self._server = server
        self.portstr = path
        try:
            super().open()
        finally:
            self.portstr = url

    def write(self, data: Any) -> int | None:
        """Write like a serial port, then let the device answer what was written.

        The bytes go out with one os.write when the pty takes them all (it does, short of a full buffer);
        pyserial's write, which polls with select around its write timeout after every os.write, only
        writes what that did not take.
        """
        if not self.is_open:
            raise serial.PortNotOpenError()
        d = data if type(data) is bytes else to_bytes(data)
        try:
            n = os.write(self.fd, d)
        except OSError as exc:  # pyserial's write: these are "try again", any other is the port gone
            if exc.errno not in (errno.EAGAIN, errno.EALREADY, errno.EWOULDBLOCK, errno.EINPROGRESS, errno.EINTR):
                raise serial.SerialException(f"write failed: {exc}") from exc
            n = 0
        if n < len(d):
            n += super().write(d[n:]) or 0
        if self._server is not None and n:
            self._server.answer(n)
        return n
