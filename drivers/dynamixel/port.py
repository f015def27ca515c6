"""A dynamixel-sdk PortHandler that opens any pyserial URL, with bounded reply deadlines.

The SDK's `PortHandler` opens plain device paths only (`serial.Serial(port=...)`) and only at
the baud rates of its own table. `UrlPortHandler` opens through `serial.serial_for_url` (via the
project's `open_serial`), so `/dev/ttyUSB0`, a pty slave path, `spy:///dev/ttyUSB0?file=trace.txt`
(a hex trace of every byte), `socket://host:port` and `loop://` all work under the SDK's packet
handlers and group objects unchanged.

Three more changes, all about time:

- The reply deadline is the SDK's formula, tx time of the expected bytes + 2 x latency timer +
  2 ms, but with the latency timer a parameter (the SDK hard-codes 16 ms, an FTDI adapter's
  default; a U2D2 set to 1 ms, a pty or a socket need far less).
- Time is the monotonic clock (the SDK uses `time.time()`, which jumps with NTP).
- `readPort` waits for the bytes it is asked for (select on the port's file descriptor) up to
  the reply deadline instead of spinning on a non-blocking read (the SDK's receive loops call it
  back to back), so waiting for a reply costs no CPU. After a hard deadline (twice the reply
  deadline) it returns nothing at all: a babbling line cannot keep the SDK's receive loop alive.
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import termios
import time
from typing import Any

import anycrc
import serial
from dynamixel_sdk import PortHandler, Protocol2PacketHandler

from drivers.serial_port import open_serial

LATENCY_TIMER_MS = 16.0
"""The SDK's latency timer [ms] (an FTDI adapter's default)."""
MARGIN_MS = 2.0
"""The SDK's fixed margin on every reply deadline [ms]."""
_POLL_S = 0.0002
"""Poll interval [s] for ports without a file descriptor (loop://)."""
_CRC = anycrc.Model("CRC16-BUYPASS")
_SYNC = b"\xff\xff\xfd"


class Protocol2Handler(Protocol2PacketHandler):
    """The SDK's Protocol 2.0 packet handler (framing, receive, group instructions), with three methods replaced.

    - `updateCRC`: the same CRC (polynomial 0x8005, init 0, MSB first: CRC-16/BUYPASS) computed in C
      by `anycrc` instead of a Python loop over a table, a fifth of the host's time per bus cycle.
    - `addStuffing`: the SDK builds the stuffed packet and throws it away, so it never stuffs what
      it sends; this one stuffs in place (only when the body holds FF FF FD, which the driver's own
      packets never do) and otherwise returns at once instead of filling a 1024-entry scratch list.
    - `removeStuffing`: the SDK's drops a data byte of a status packet with stuffing followed later by
      `FF FD FD` (found by benchmarks/fuzzing); this one removes exactly the stuffing bytes.
    """

    def updateCRC(self, crc_accum: int, data_blk_ptr: Any, data_blk_size: int) -> int:
        """CRC-16/BUYPASS of the first `data_blk_size` bytes, continuing from `crc_accum`."""
        return int(_CRC.calc(bytes(data_blk_ptr[:data_blk_size]), crc_accum))

    def addStuffing(self, packet: list[int]) -> list[int]:
        """FF FF FD in INST..PARAMS becomes FF FF FD FD, LEN grows to match (in place)."""
        length = packet[5] | packet[6] << 8
        body = bytes(packet[7:5 + length])
        if _SYNC not in body:
            return packet
        stuffed = body.replace(_SYNC, _SYNC + b"\xfd")
        new_length = len(stuffed) + 2
        packet[:] = [*packet[:5], new_length & 0xFF, new_length >> 8, *stuffed, 0, 0]
        return packet

    def removeStuffing(self, packet: list[int]) -> list[int]:
        """FF FF FD FD in INST..PARAMS back to FF FF FD, LEN shrunk to match (in place; the CRC kept).

        The SDK's own compacts the list while it reads bytes it has already overwritten, so once it has
        removed one stuffing byte it takes a later `FF FD FD` for stuffing too and drops a data byte.
        """
        length = packet[5] | packet[6] << 8
        body = bytes(packet[7:5 + length])
        if _SYNC + b"\xfd" not in body:
            return packet
        plain = body.replace(_SYNC + b"\xfd", _SYNC)
        new_length = len(plain) + 2
        packet[:] = [*packet[:5], new_length & 0xFF, new_length >> 8, *plain, *packet[5 + length:7 + length]]
        return packet


class UrlPortHandler(PortHandler):
    """PortHandler over `serial.serial_for_url`: device paths and pyserial URLs.

    `latency_timer_ms` and `margin_ms` shape the reply deadline; `broadcast_timeout_ms`, if
    set, caps the SDK's broadcast-ping wait (which otherwise waits for 252 servos, about 0.8 s
    at 1 Mbps).
    """

    def __init__(self, port_name: str, latency_timer_ms: float = LATENCY_TIMER_MS,
                 margin_ms: float = MARGIN_MS, broadcast_timeout_ms: float | None = None) -> None:
        super().__init__(port_name)
        self.latency_timer_ms = float(latency_timer_ms)
        self.margin_ms = float(margin_ms)
        self.broadcast_timeout_ms = broadcast_timeout_ms
        self._fd: int | None = None
        self._raw_fd: int | None = None
        self._hard_deadline = 0.0

    # --- opening ----------------------------------------------------------------------------
    def openPort(self) -> bool:
        """Open the port at `baudrate`; raises DeviceDisconnected (naming the device) if it cannot."""
        return self.setBaudRate(self.baudrate)

    def setBaudRate(self, baudrate: int) -> bool:
        """Any positive rate pyserial accepts (a pty or URL has no baud-rate table)."""
        if baudrate <= 0:
            return False
        self.baudrate = int(baudrate)
        return self.setupPort(self.baudrate)

    def setupPort(self, cflag_baud: int) -> bool:
        """(Re)open the port through `open_serial`, non-blocking reads."""
        if self.is_open:
            self.closePort()
        self.attach(open_serial(self.port_name, self.baudrate, 0))
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def attach(self, ser: serial.SerialBase) -> serial.SerialBase | None:
        """Use an open pyserial port (read timeout 0) from now on; returns the one it replaces.

        A plain serial port is then read with os.read after select, and written with os.write
        (pyserial's read and write cost a select and Timeout objects per call); anything else
        (spy://, socket://, loop://, a test's own port) keeps its own read and write.
        """
        old, self.ser = self.ser, ser
        self.is_open = True
        self.is_using = False
        try:
            self._fd = ser.fileno()
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            self._fd = None
        self._raw_fd = self._fd if type(ser) is serial.Serial else None
        return old

    def closePort(self) -> None:
        """Close the port (and flush a spy:// trace file); never raises."""
        ser, self.ser = self.ser, None
        self.is_open = False
        self.is_using = False
        self._fd = self._raw_fd = None
        if ser is None:
            return
        with contextlib.suppress(Exception):  # closing a port that is gone must not fail
            ser.close()
        output = getattr(getattr(ser, "formatter", None), "output", None)
        if output is not None and output not in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                output.close()

    def clearPort(self) -> None:
        """Drop unread input; a vanished port raises SerialException (termios errors included)."""
        try:
            self.ser.reset_input_buffer()
        except termios.error as exc:
            raise serial.SerialException(f"cannot flush input: {exc}") from exc

    # --- time -------------------------------------------------------------------------------
    def getCurrentTime(self) -> float:
        """Monotonic time [ms]."""
        return time.monotonic() * 1000.0

    def setPacketTimeout(self, packet_length: int) -> None:
        """Reply deadline for `packet_length` bytes: their tx time + 2 x latency timer + margin."""
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * self.latency_timer_ms + self.margin_ms
        self._hard_deadline = self.packet_start_time + 2.0 * self.packet_timeout + 1.0

    def setPacketTimeoutMillis(self, msec: float) -> None:
        """A deadline of `msec` from now (capped by `broadcast_timeout_ms` when that is set)."""
        if self.broadcast_timeout_ms is not None:
            msec = min(msec, self.broadcast_timeout_ms)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = msec
        self._hard_deadline = self.packet_start_time + 2.0 * msec + 1.0

    def remaining_ms(self) -> float:
        """Time left before the current reply deadline [ms] (negative once it has passed)."""
        return self.packet_start_time + self.packet_timeout - self.getCurrentTime()

    # --- bytes ------------------------------------------------------------------------------
    def readPort(self, length: int) -> bytes:
        """Up to `length` bytes: what has arrived, else wait for the first one until the reply deadline."""
        if length <= 0:
            return b""
        now = self.getCurrentTime()
        if now > self._hard_deadline:
            return b""
        remaining = (self.packet_start_time + self.packet_timeout - now) / 1000.0
        if self._raw_fd is not None:
            ready, _, _ = select.select([self._raw_fd], [], [], max(0.0, remaining))
            if not ready:
                return b""
            data = os.read(self._raw_fd, length)
            if not data:  # what pyserial says in this case
                raise serial.SerialException("device reports readiness to read but returned no data "
                                             "(device disconnected or multiple access on port?)")
            return data
        data = self.ser.read(length)
        if data:
            return data
        if remaining <= 0:
            return b""
        if self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], remaining)
            if not ready:
                return b""
        else:
            end = time.monotonic() + remaining
            while not self.ser.in_waiting:
                left = end - time.monotonic()
                if left <= 0:
                    break
                time.sleep(min(_POLL_S, left))
        return self.ser.read(length)

    def writePort(self, packet: Any) -> int:
        """Write a packet (a list of ints or bytes); returns the bytes written.

        A plain serial port takes it with one os.write (pyserial's write polls with select around
        its write timeout); whatever that does not take goes through pyserial's write.
        """
        data = bytes(packet)
        if self._raw_fd is not None:
            try:
                done = os.write(self._raw_fd, data)
            except BlockingIOError:
                done = 0
            if done == len(data):
                return done
            return done + self.ser.write(data[done:])
        return self.ser.write(data)
