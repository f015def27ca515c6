"""A device served on a pseudo-terminal by one daemon thread: the lifecycle every pty emulator shares.

The pulse card and the Dynamixel bus are both "bytes in on a pty, bytes out": one server thread
reads what the host wrote and answers. This base owns the pty, the thread, the live fault plan and
its lock, and the states started / stopped / unplugged; a device implements `_serve_bytes(data)` (what
to do with the bytes one read brought, possibly none) and may extend `_close()`.

A lockstep device may instead answer in line (`start_inline`): no thread; the host opens the device by
its `inline_url` (`lockstep:///dev/pts/N`, sim_backends/serial_handlers), whose every write is followed,
in the host's own thread, by the device reading those bytes off the pty and writing its replies. The
bytes still cross the kernel's tty layer both ways; what goes is the hand-over of the interpreter
between two threads at every exchange, which cost the lockstep bench about half of each driver round
trip (issue 15: 350 us median per exchange, 100 us of it the card's own work).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import ClassVar, Generic, Self, TypeVar

import serial

from sim_backends.link_faults import LinkFaults
from sim_backends.pty_port import PtyPort

_log = logging.getLogger(__name__)

INLINE_SCHEME = "lockstep://"
"""The pyserial URL scheme of a device served in line (sim_backends/serial_handlers/protocol_lockstep.py)."""
INLINE_ARRIVAL_TIMEOUT_S = 0.5
"""How long an in-line device waits for the bytes the host has just written to come out of the pty [s]
(microseconds on an idle machine; past this the bytes are lost to the device, as a line's are)."""
_INLINE: dict[str, PtyServer] = {}
"""Devices served in line, by pty slave path."""

if "sim_backends.serial_handlers" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("sim_backends.serial_handlers")


def inline_server(path: str) -> PtyServer | None:
    """The device served in line on the pty slave `path`, if one is."""
    return _INLINE.get(path)

Plan = TypeVar("Plan", bound=LinkFaults)

READ_CHUNK = 4096
READ_TIMEOUT_S = 0.001
"""How long one read waits for the host's bytes [s]: the server's latency floor."""
DEVICE_PRIORITY = 15
"""The server thread's `SCHED_FIFO` priority when its process runs on the real-time scheduler (a real-time
run, hil/run/realtime_priority.py): an emulated device stands for hardware that answers in microseconds,
so it preempts the run's camera, vision and recorder threads; the control thread is higher still."""


def _device_thread_priority() -> None:
    """Raise the calling server thread to `DEVICE_PRIORITY` if the process is on `SCHED_FIFO`."""
    if not hasattr(os, "sched_getscheduler"):
        return
    with contextlib.suppress(OSError):
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(DEVICE_PRIORITY))


class PtyServer(ABC, Generic[Plan]):
    """A device on a `PtyPort` served by a daemon thread; ``with Server(...) as device:``."""

    #: the server thread's name, and the device's in log messages
    thread_name: ClassVar[str] = "pty device"

    def __init__(self, faults: Plan) -> None:
        self._faults = faults
        self._lock = threading.RLock()
        self._port = PtyPort()
        self._device_path = self._port.device_path
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._unplug = threading.Event()
        self._done = threading.Event()
        self.error: BaseException | None = None
        """The exception that ended the server thread, if one did (it is also logged)."""
        self.idle_poll_s = READ_TIMEOUT_S
        """How long one read waits for bytes before `_serve_bytes(b"")` [s]: a device whose state runs
        on the wall clock between requests polls at `READ_TIMEOUT_S`; one that only moves when the
        host writes (lockstep) may wait longer and leave the interpreter to the host."""

    @property
    def device_path(self) -> str:
        """The pty slave path a host opens (pyserial, the vendor SDK)."""
        return self._device_path

    @property
    def faults(self) -> Plan:
        """The live fault plan; change its fields while holding :attr:`lock`."""
        return self._faults

    @faults.setter
    def faults(self, plan: Plan) -> None:
        with self._lock:
            self._faults = plan

    @property
    def lock(self) -> threading.RLock:
        """The lock around the device and its fault plan, for multi-step inspection."""
        return self._lock

    @property
    def inline_url(self) -> str:
        """The pyserial URL a host opens to be answered in line (after `start_inline`)."""
        return INLINE_SCHEME + self._device_path

    @property
    def inline(self) -> bool:
        """True while the device answers in the host's thread (`start_inline`)."""
        return _INLINE.get(self._device_path) is self

    @property
    def running(self) -> bool:
        """True while the server thread is serving."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> Self:
        """Start serving in a daemon thread; returns self. A second call is a no-op."""
        if self.inline:
            raise RuntimeError(f"{self.thread_name} on {self._device_path} is already answered in line")
        if self._thread is None and not self._done.is_set():
            self._thread = threading.Thread(target=self._serve, name=f"{self.thread_name} {self._device_path}",
                                            daemon=True)
            self._thread.start()
        return self

    def start_inline(self) -> Self:
        """Answer in the host's thread, through `inline_url`, instead of a server thread; returns self.
        Only for a device whose state moves only when the host writes (lockstep)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.thread_name} on {self._device_path} is already served by its thread")
        if not self._done.is_set():
            _INLINE[self._device_path] = self
        return self

    def answer(self, n_bytes: int) -> None:
        """Serve the `n_bytes` the host has just written (the in-line URL's write calls this): read them off
        the pty as they come out of the kernel, as the server thread would, and write the replies. A bug in
        the device stops it for good (as it would end its thread) and is kept in `error` and logged."""
        if _INLINE.get(self._device_path) is not self or self._stop.is_set():  # not self.inline
            return
        deadline = time.monotonic() + INLINE_ARRIVAL_TIMEOUT_S
        port, unplugged = self._port, self._unplug.is_set
        try:
            while n_bytes > 0 and not unplugged():
                # normally the bytes are out of the kernel at once: the port's read takes them without a select
                data = port.read(READ_CHUNK, max(0.0, deadline - time.monotonic()))
                if not data:
                    return
                n_bytes -= len(data)
                self._serve_bytes(data)
            self._poll_later()
        except Exception as exc:
            self._fail_inline(exc)

    def _poll_later(self) -> None:
        """Leave the device's next timed duty (`_idle_due_s`) to a timer, as its thread's idle read would do it."""
        due = self._idle_due_s()
        if due is not None and self.inline:
            timer = threading.Timer(due, self._poll_inline)
            timer.daemon = True
            timer.start()

    def _poll_inline(self) -> None:
        try:
            if self.inline and not self._unplug.is_set():
                self._serve_bytes(b"")
                self._poll_later()
        except Exception as exc:
            self._fail_inline(exc)

    def _fail_inline(self, exc: Exception) -> None:
        self.error = exc
        _log.exception("%s on %s stopped", self.thread_name, self._device_path)
        _INLINE.pop(self._device_path, None)

    def _idle_due_s(self) -> float | None:
        """How soon [s] a device served in line must see an idle read (`_serve_bytes(b"")`) although the host
        writes nothing (a partial frame's inter-byte timeout, say); None: not before the host's next write."""
        return None

    def stop(self) -> None:
        """Stop serving, join the thread and close the pty. Idempotent."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        self._close()

    def unplug(self) -> None:
        """Hang up the pty, as if the USB cable were pulled; the host's I/O then fails."""
        self._unplug.set()
        if self.running and self._thread is not threading.current_thread():
            self._done.wait()
        else:
            self._close()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the device is stopped or unplugged; False on timeout."""
        return self._done.wait(timeout)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _close(self) -> None:
        """Release the pty (and whatever a device adds); the device is done."""
        if _INLINE.get(self._device_path) is self:
            del _INLINE[self._device_path]
        self._port.close()
        self._done.set()

    def _serve(self) -> None:
        _device_thread_priority()
        try:
            while not self._stop.is_set() and not self._unplug.is_set():
                self._serve_bytes(self._port.read(READ_CHUNK, self.idle_poll_s))
        except Exception as exc:  # a bug in the device must not vanish with its thread
            self.error = exc
            _log.exception("%s on %s stopped", self.thread_name, self._device_path)
        finally:
            if self._unplug.is_set():
                self._close()
            self._done.set()

    def _send_replies(self, frames: Sequence[bytes], delay_s: float = 0.0) -> None:
        """Write reply frames, all `delay_s` late (an injected late reply): `_send_scheduled`."""
        if delay_s <= 0:  # all due at once: one write, as `_send_scheduled` makes of them
            if frames:
                self._port.write(b"".join(frames))
            return
        self._send_scheduled([(delay_s, frame) for frame in frames])

    def _send_scheduled(self, schedule: Sequence[tuple[float, bytes]]) -> None:
        """Write each frame of `schedule` its delay [s] after now, in order (the delays do not decrease): the
        server thread sleeps through them; a device answering in line writes the due ones at once and leaves
        the rest to a timer thread, so that the host's read finds them as late as the thread would send them."""
        if len(schedule) == 1 and schedule[0][0] <= 0:  # one reply, due at once: the common case
            self._port.write(schedule[0][1])
            return
        start = time.monotonic()
        now = [frame for delay, frame in schedule if delay <= 0]
        if now:  # one write for the replies due at once (a serial line carries no frame boundaries)
            self._port.write(b"".join(now))
        later = [(delay, frame) for delay, frame in schedule if delay > 0]
        if later and self.inline:
            threading.Thread(target=self._send_from, args=(start, later), daemon=True,
                             name=f"{self.thread_name} late replies").start()
        elif later:
            self._send_from(start, later)

    def _send_from(self, start: float, schedule: Sequence[tuple[float, bytes]]) -> None:
        for delay, frame in schedule:
            time.sleep(max(0.0, start + delay - time.monotonic()))
            self._port.write(frame)

    @abstractmethod
    def _serve_bytes(self, data: bytes) -> None:
        """Take the bytes one read brought (b"" when the line was idle) and write any replies."""
