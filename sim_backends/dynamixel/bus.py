"""The emulated Dynamixel bus: N XM430-W350 servos behind a pseudo-terminal, served by a daemon thread.

A host opens :attr:`DynamixelBusEmulator.device_path` as it would open a U2D2's ``/dev/ttyUSB0``
(dynamixel-sdk's own ``PortHandler`` works unchanged). The thread reads the pty, parses Protocol
2.0 packets (:mod:`packet`), passes them through the fault plan, lets the servos that hear them
execute them (:mod:`dispatch`) and writes their status packets back. A lock guards the servos,
so tests may read ground truth and inject faults while the host talks.

Clocks. ``mode="realtime"``: the bus time is the wall clock (``time.monotonic``, from the
emulator's creation) and status packets wait their Return Delay Time for real. ``mode=
"lockstep"``: simulated time advances only by exactly ``period_s`` each time the host writes
Goal Position (a WRITE, SYNC_WRITE or BULK_WRITE whose data covers address 116, or an ACTION
running a registered one): the goals are applied at the current time, then the servos move for
one period. So a host's write-then-read cycle gives the same trajectory on any machine. Return
Delay Time then only orders replies; :meth:`advance` moves the clock for tests.

Bus Watchdog. Each servo measures host silence between instructions addressed to it (unicast,
broadcast, or a SYNC/BULK packet listing its ID), in bus time: on the wall clock in real time, in
simulated time in lockstep, where the clock runs on other servos' goal writes and
:meth:`advance`; a servo that is written every period never trips, one left out for longer than
its Bus Watchdog trips at exactly that deadline.

Baud rate. A pty carries bytes at any speed, so the emulator reads the speed the host set
(``termios.tcgetattr`` on its own descriptor of the pty slave, the speed pyserial and the SDK's
``PortHandler`` set with ``tcsetattr``) whenever bytes arrive. A servo hears (and answers)
only bytes sent at the rate its Baud Rate(8) selects; bytes no servo can hear are dropped and
counted (``baud_mismatch_bytes``), as garbage would be on a real line. A baud scan therefore
finds each servo only at its own rate, and a servo answers a Baud Rate write at the old rate,
then only at the new one.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import termios
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from sim_backends.dynamixel.dispatch import Dispatcher, Reply
from sim_backends.dynamixel.faults import HARDWARE_ERROR_BITS, DynamixelFaultPlan
from sim_backends.dynamixel.packet import BROADCAST_ID, CrcFailure, Packet, PacketParser
from sim_backends.dynamixel.servo import BAUD_RATES, DEFAULT_FIRMWARE, Servo
from sim_backends.pty_server import PtyServer

_MODES = ("lockstep", "realtime")
_SPEEDS = {getattr(termios, f"B{n}"): n for n in BAUD_RATES.values() if hasattr(termios, f"B{n}")}
_BOTHER = 0o010000
"""Linux: a speed set as a number (termios2), not one of the B constants."""
_TCGETS2 = 0x802C542A
_TERMIOS2 = struct.Struct("=4IB19s2I")


@dataclass(frozen=True, slots=True)
class ServoSpec:
    """One servo on the bus at power-on.

    ``shaft`` is the initial shaft position [counts, float ok]; ``baudrate`` its Baud Rate(8)
    index (None: the bus's rate); ``settings`` initial control-table values by e-manual name
    (EEPROM or RAM, e.g. ``{"Operating Mode": 5, "Return Delay Time": 0}``), as if written
    before this power-on.
    """

    id: int
    model: str = "XM430-W350"
    shaft: float = 2048.0
    baudrate: int | None = None
    firmware: int = DEFAULT_FIRMWARE
    settings: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class EmulatorStats:
    """A snapshot of the bus emulator's counters."""

    rx_packets: int
    """Intact instruction packets received (before receive faults)."""
    replies_sent: int
    """Status packets written to the port (after transmit faults)."""
    crc_errors: int
    """Packets rejected for their CRC, injected receive corruptions included."""
    bad_length: int
    bad_header: int
    timeouts: int
    """Partial packets abandoned after the inter-byte timeout."""
    garbage_bytes: int
    baud_mismatch_bytes: int
    """Bytes sent at a rate no servo listens at."""
    dropped_rx: int
    corrupted_rx: int
    dropped_tx: int
    corrupted_tx: int
    truncated_tx: int
    ignored_silent: int
    """Packets a silent servo would have heard."""
    hardware_errors_injected: int
    periods: int
    """Lockstep periods run on Goal Position writes."""
    time_s: float
    """Bus time [s]."""


def _host_speed(fd: int) -> int | None:
    """The bit rate the host set on the pty, None if unknown."""
    try:
        speed = termios.tcgetattr(fd)[5]
    except (termios.error, OSError):
        return None
    if speed == _BOTHER:
        try:
            raw = fcntl.ioctl(fd, _TCGETS2, bytes(_TERMIOS2.size))
            return int(_TERMIOS2.unpack(raw)[-1])
        except OSError:
            return None
    return _SPEEDS.get(speed)


class DynamixelBusEmulator(PtyServer[DynamixelFaultPlan]):
    """Servos on a pty; ``with DynamixelBusEmulator([ServoSpec(1), ServoSpec(2)]) as bus:``."""

    def __init__(self, servos: Sequence[ServoSpec | int], *, mode: str = "lockstep", period_s: float = 0.02,
                 baudrate: int = 1_000_000, faults: DynamixelFaultPlan | None = None, seed: int = 0) -> None:
        """Create the servos and the pty (not yet served; see :meth:`start`).

        ``seed`` seeds the default (fault-free) plan when ``faults`` is None; a given plan keeps
        its own. ValueError on a bad mode, period, baud rate, spec or duplicate ID.
        """
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {', '.join(_MODES)}, got {mode!r}")
        if not period_s > 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        index = {rate: i for i, rate in BAUD_RATES.items()}.get(baudrate)
        if index is None:
            raise ValueError(f"baudrate must be one of {', '.join(map(str, BAUD_RATES.values()))}, got {baudrate}")
        specs = [s if isinstance(s, ServoSpec) else ServoSpec(int(s)) for s in servos]
        ids = [s.id for s in specs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"servo IDs must be unique, got {ids}")
        super().__init__(faults if faults is not None else DynamixelFaultPlan(seed=seed))
        self.mode = mode
        self.period_s = float(period_s)
        self.baudrate = baudrate
        self._epoch = time.monotonic()
        self._sim_time = 0.0
        self._servos = [Servo(s.id, model=s.model, shaft=s.shaft, firmware=s.firmware, settings=s.settings,
                              baud_index=index if s.baudrate is None else s.baudrate) for s in specs]
        self._parser = PacketParser()
        self._dispatch = Dispatcher()
        self._speed_fd: int | None = os.open(self._device_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._rx_speed: int | None = None
        self._idle = threading.Condition()
        self._idle_reads = 0
        self._rx_packets = 0
        self._replies_sent = 0
        self._baud_mismatch = 0
        self._ignored_silent = 0
        self._periods = 0
        self._extra = {"crc_errors": 0, "bad_length": 0, "bad_header": 0, "timeouts": 0, "garbage_bytes": 0}

    # ----------------------------------------------------------------- lifecycle

    @property
    def time(self) -> float:
        """Bus time [s]: simulated (lockstep) or wall-clock since creation (realtime)."""
        return self._sim_time if self.mode == "lockstep" else time.monotonic() - self._epoch

    @property
    def ids(self) -> tuple[int, ...]:
        """The servos' present IDs, in power-on order."""
        with self._lock:
            return tuple(s.id for s in self._servos)

    def wait_idle(self, timeout: float = 1.0) -> bool:
        """Block until every byte the host wrote before this call has been read and executed.

        For tests that inspect the servos right after a packet that has no reply (a SYNC_WRITE):
        returns after the server thread found the line empty twice (at once for a bus answering in line).
        False on timeout or when not serving.
        """
        if self.inline:
            return True  # every byte the host wrote was executed before its write returned
        deadline = time.monotonic() + timeout
        with self._idle:
            target = self._idle_reads + 2
            while self._idle_reads < target:
                left = deadline - time.monotonic()
                if left <= 0 or not self.running:
                    return False
                self._idle.wait(min(left, 0.05))
        return True

    def _close(self) -> None:
        """The pty and the descriptor the line speed is read through."""
        with self._lock:
            if self._speed_fd is not None:
                with contextlib.suppress(OSError):
                    os.close(self._speed_fd)
                self._speed_fd = None
        super()._close()

    # ----------------------------------------------------------------- test hooks

    def servo(self, servo_id: int) -> Servo:
        """The servo whose ID is ``servo_id`` now (ground truth: ``shaft``, ``hardware_error``...)."""
        with self._lock:
            for s in self._servos:
                if s.id == servo_id:
                    if self.mode == "realtime":
                        s.update(self.time)
                    return s
        raise KeyError(f"no servo with ID {servo_id} on the bus (IDs: {self.ids})")

    def inject_hardware_error(self, servo_id: int, kind: str) -> None:
        """A hardware error (``overload``, ``overheating``, ``input_voltage``, ``motor_encoder``,
        ``electrical_shock``) on one servo now: Hardware Error Status and the Alert bit until REBOOT,
        and torque off if the servo's Shutdown(63) has the error's bit (52 by default: overheating,
        electrical shock, overload)."""
        if kind not in HARDWARE_ERROR_BITS:
            raise ValueError(f"unknown hardware error {kind!r}; one of {', '.join(HARDWARE_ERROR_BITS)}")
        with self._lock:
            self.servo(servo_id).inject(kind, self.time)
            self._faults.hardware_errors_injected += 1

    def set_silent(self, servo_id: int, silent: bool = True) -> None:
        """Make a servo deaf and mute (it executes and answers nothing; its shaft keeps moving), or not."""
        with self._lock:
            self.servo(servo_id)
            if silent:
                self._faults.silent_ids.add(servo_id)
            else:
                self._faults.silent_ids.discard(servo_id)

    def block(self, servo_id: int, counts: float | None) -> None:
        """An obstruction at shaft position ``counts`` (None removes it) on one servo."""
        with self._lock:
            self.servo(servo_id).block(counts, self.time)

    def advance(self, dt: float) -> None:
        """Lockstep only: move the simulated clock ``dt`` seconds on without host traffic."""
        if self.mode != "lockstep":
            raise RuntimeError("advance() is for the lockstep clock; a realtime bus follows the wall clock")
        if dt < 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        with self._lock:
            self._sim_time += dt
            self._advance_to(self._sim_time)

    @property
    def stats(self) -> EmulatorStats:
        """A consistent snapshot of the counters."""
        with self._lock:
            rx, plan, extra = self._parser, self._faults, self._extra
            return EmulatorStats(
                rx_packets=self._rx_packets,
                replies_sent=self._replies_sent,
                crc_errors=rx.crc_errors + extra["crc_errors"],
                bad_length=rx.bad_length + extra["bad_length"],
                bad_header=rx.bad_header + extra["bad_header"],
                timeouts=rx.timeouts + extra["timeouts"],
                garbage_bytes=rx.garbage_bytes + extra["garbage_bytes"],
                baud_mismatch_bytes=self._baud_mismatch,
                dropped_rx=plan.dropped_rx,
                corrupted_rx=plan.corrupted_rx,
                dropped_tx=plan.dropped_tx,
                corrupted_tx=plan.corrupted_tx,
                truncated_tx=plan.truncated_tx,
                ignored_silent=self._ignored_silent,
                hardware_errors_injected=plan.hardware_errors_injected,
                periods=self._periods,
                time_s=self.time,
            )

    # ----------------------------------------------------------------- server thread

    thread_name = "dynamixel bus"

    def _serve_bytes(self, data: bytes) -> None:
        schedule, due = [], 0.0
        for reply in self._process(data):
            # each status packet after the one before it: the servo's Return Delay Time (real time only), and an
            # injected late reply
            due += reply.late_s + (reply.delay_s if self.mode == "realtime" else 0.0)
            schedule.append((due, reply.data))
        self._send_scheduled(schedule)
        if not data:
            with self._idle:
                self._idle_reads += 1
                self._idle.notify_all()

    def _idle_due_s(self) -> float | None:
        """A partial packet in the parser: its inter-byte timeout must run out (and the rest be searched again)
        even if the host writes nothing more."""
        with self._lock:
            return self._parser.timeout_s * 1.2 if self._parser.pending else None

    def _process(self, data: bytes) -> list[Reply]:
        """Feed received bytes (or the idle line) to the parser; return the replies to send."""
        wall = time.monotonic()
        with self._lock:
            if self.mode == "realtime":
                self._advance_to(wall - self._epoch)
            if data:
                speed = _host_speed(self._speed_fd) if self._speed_fd is not None else None
                if not any(s.baudrate == speed for s in self._servos):
                    self._baud_mismatch += len(data)
                    return []
                self._rx_speed = speed
                events = self._parser.feed(data, wall)
            else:
                events = self._parser.poll(wall)
            replies: list[Reply] = []
            for event in events:
                replies += self._handle(event)
            return replies

    def _hearing(self, packet_id: int) -> list[Servo]:
        silent = self._faults.silent_ids
        hearing = [s for s in self._servos if s.baudrate == self._rx_speed and s.protocol == 2]
        if silent and any(s.id in silent and (packet_id in (BROADCAST_ID, s.id)) for s in hearing):
            self._ignored_silent += 1
        return [s for s in hearing if s.id not in silent]

    def _handle(self, event: Packet | CrcFailure) -> list[Reply]:
        if isinstance(event, CrcFailure):
            return self._send(self._dispatch.crc_failure(event, self._hearing(event.id)).replies)
        self._rx_packets += 1
        wire = self._faults.on_rx(event.raw)
        if wire is None:
            return []
        if wire != event.raw:  # a corrupted packet: parse it again, it usually fails its CRC
            scratch = PacketParser()
            found = scratch.feed(wire) + scratch.poll(float("inf"))
            for name in self._extra:
                self._extra[name] += getattr(scratch, name)
            replies: list[Reply] = []
            for again in found:
                if isinstance(again, CrcFailure):
                    replies += self._send(self._dispatch.crc_failure(again, self._hearing(again.id)).replies)
                else:
                    replies += self._execute(again)
            return replies
        return self._execute(event)

    def _execute(self, packet: Packet) -> list[Reply]:
        now = self.time
        outcome = self._dispatch.handle(packet, self._hearing(packet.id), now)
        if self.mode == "lockstep" and outcome.goal_written:
            self._sim_time += self.period_s
            self._periods += 1
            self._advance_to(self._sim_time)
        return self._send(outcome.replies)

    def _send(self, replies: list[Reply]) -> list[Reply]:
        out: list[Reply] = []
        for reply in replies:
            wire = self._faults.on_tx(reply.data)
            if wire is not None:
                out.append(Reply(reply.servo_id, reply.delay_s, wire, self._faults.take_delay()))
                self._replies_sent += 1
        return out

    def _advance_to(self, now: float) -> None:
        """Run scheduled hardware errors due by ``now``, then bring every servo's clock to ``now``."""
        for due in self._faults.due_hardware_errors(now):
            for s in self._servos:
                if s.id == due.id:
                    s.inject(due.kind, max(due.at_s, s.time))
        for s in self._servos:
            s.update(now)
