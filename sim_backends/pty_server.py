"""A device served on a pseudo-terminal by one daemon thread: the lifecycle every pty emulator shares.

The pulse card and the Dynamixel bus are both "bytes in on a pty, bytes out": one server thread
reads what the host wrote and answers. This base owns the pty, the thread, the live fault plan and
its lock, and the states started / stopped / unplugged; a device implements `_serve_bytes(data)` (what
to do with the bytes one read brought, possibly none) and may extend `_close()`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
from abc import ABC, abstractmethod
from typing import ClassVar, Generic, Self, TypeVar

from sim_backends.link_faults import LinkFaults
from sim_backends.pty_port import PtyPort

_log = logging.getLogger(__name__)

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
    def running(self) -> bool:
        """True while the server thread is serving."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> Self:
        """Start serving in a daemon thread; returns self. A second call is a no-op."""
        if self._thread is None and not self._done.is_set():
            self._thread = threading.Thread(target=self._serve, name=f"{self.thread_name} {self._device_path}",
                                            daemon=True)
            self._thread.start()
        return self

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

    @abstractmethod
    def _serve_bytes(self, data: bytes) -> None:
        """Take the bytes one read brought (b"" when the line was idle) and write any replies."""
