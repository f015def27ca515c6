"""ArmDriver for the FPGA pulse card: joint angles over the serial pulse-train protocol.

One MOVE round trip per control period: the host turns each absolute joint target into an
absolute step target (round half to even), sends the difference to where the card's queue
will end (`planned`), and gets the card's STATUS back in the same exchange. A configured
gripper is one more card axis (axis n_joints): the host keeps its closure target and moves the
axis toward it within the gripper's rate and acceleration limits in the same MOVE frame.

A lossy link on a real-time card: the per-period exchange is bounded by the period, not by
`reply_timeout`. Each try waits a few wire times of the request and its reply (`try_timeout`: 6 ms
at 1 Mbaud for six axes, where MOVE and STATUS take 1.5 ms on the wire), tries are repeated (same
SEQ: the card answers a duplicate from its cache, never queues it twice) until half the period is
spent, and a period whose MOVE got no answer is a late period (`drivers.link_health`): the last
STATUS stands (its `planned` moved on by that MOVE's counts, which most likely landed: a slow answer
is far likelier than a lost request), and the next period takes that MOVE's answer if it has come since (a slow link),
else asks STATUS where the card's queue ends, before it sends a MOVE relative to it. The driver
never sends a MOVE into a full queue (a late period too). A queue that runs dry while streaming
gets one more period of lead (up to `_MAX_LEAD`), so a loop that is often late does not restart the
motors from rest every time. A lockstep card waits for the host, so there every request keeps its
whole `retries` x `reply_timeout` budget.
"""

from __future__ import annotations

import logging
import math
import os
import select
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import serial

from drivers.base import ArmDriver, JointSpec, JointState
from drivers.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from drivers.jaw import jaw_closure, jaw_position
from drivers.pacing import Pacer
from drivers.pulse_card.config import PulseCardConfig
from drivers.pulse_card.profile import steps_toward
from drivers.pulse_card.wire import (
    ACK_BIT,
    FRAME_OVERHEAD,
    NAK,
    Command,
    Fault,
    Flag,
    Frame,
    FrameParser,
    Identity,
    NakReason,
    Status,
    bit_names,
    encode_enable,
    encode_frame,
    encode_move,
    encode_zero,
    move_layout,
)
from drivers.serial_port import open_serial

_log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
_MAX_RAMP_SEGMENTS = 200
_STATUS_MAX_AGE = 0.002  # s: a MOVE's STATUS older than this is re-polled on a real-time card
_PERIOD_SHARE = 0.5  # of the period, the most a real-time card's per-period exchange may take
_WIRE_TIMES_PER_TRY = 4  # a try's timeout, in wire times of the request and its reply
_MIN_TRY_TIMEOUT = 0.004  # s: a try never waits less (the host's scheduling, the USB adapter's latency)
_READ_POLL_S = 0.001  # s: how far a read may outlast its try's deadline before the port's timeout is set again
_MAX_LEAD = 3  # periods of lead a real-time card's queue may be given after underruns
_I32_MAX = 2**31 - 1
_READ_CHUNK = 4096  # bytes: one read takes whatever has come in (replies are at most 259 bytes)
_NOT_OPEN = "Attempting to use a port that is not open"  # pyserial's PortNotOpenError
_NO_DATA = ("device reports readiness to read but returned no data "  # pyserial's, for a hung-up tty
            "(device disconnected or multiple access on port?)")


def _reads_its_fd(port: serial.SerialBase) -> bool:
    """True for a POSIX serial port whose read is pyserial's own (a device path, a `lockstep://` pty): what
    it reads is what os.read of its file descriptor (non-blocking) returns, without pyserial's select and
    Timeout per call and the in_waiting ioctl before it. A port with its own read (spy://, socket://,
    loop://, a test's) is read through it."""
    return (os.name == "posix" and isinstance(port, serial.Serial) and type(port).read is serial.Serial.read
            and hasattr(port, "fd"))


@dataclass
class ProtocolCounters:
    """Host-side protocol counters, plus the card's own from its last STATUS."""

    requests: int = 0
    retransmits: int = 0
    naks: int = 0
    host_crc_errors: int = 0
    stale_replies: int = 0
    queue_underruns: int = 0  # real-time card: a MOVE that found no segment ahead of it
    card_crc_errors: int = 0
    card_duplicates: int = 0

    def as_dict(self) -> dict[str, int]:
        """Counters by name."""
        return asdict(self)


class PulseCardDriver(ArmDriver):
    """N-axis stepper arm behind the pulse card on a serial device or pyserial URL."""

    def __init__(self, config: PulseCardConfig, device: str) -> None:
        joints = [
            JointSpec(j.name, j.lower, j.upper, j.step_angle, j.max_velocity, j.min_velocity) for j in config.joints
        ]
        super().__init__(device, joints)
        self.config = config
        self.counters = ProtocolCounters()
        self.identity: Identity | None = None
        self._port: serial.SerialBase | None = None
        self._fd_reads = False  # the port is read off its file descriptor (`_reads_its_fd`)
        self._parser = FrameParser()
        self._seq = 0
        self._status: Status | None = None
        self._status_fresh = False
        self._status_host_time = 0.0
        self._last_period_us = 20_000
        self._residual = np.zeros(len(joints))
        self._step_angle = np.array([j.step_angle for j in config.joints])
        self._home = np.array([j.home for j in config.joints])
        # the same, as Python floats: a period's few per-joint products in plain float arithmetic (the same IEEE
        # double operations, in the same order, as numpy's element-wise ones) cost less than numpy calls
        self._step_list: list[float] = self._step_angle.tolist()
        self._home_list: list[float] = self._home.tolist()
        # the gripper axis' AXIS_CONFIG (the card's integer rules its per-period plan follows), once
        self._gripper_axis = None if config.gripper is None else config.gripper.axis.axis_config(len(joints))
        # the jaw's open and closed ends in steps, once: what `StepperGripper.target_steps` / `closure` map onto
        self._jaw_ends = None if config.gripper is None else (config.gripper.open_steps, config.gripper.closed_steps)
        self._n_joints = len(joints)
        self._move_layout = move_layout(config.n_axes)  # a period's MOVE payload (`encode_move`), laid out once
        self._clock_base = 0
        self._clock_last: int | None = None
        self._n_axes = config.n_axes
        self._gripper_target: float | None = None  # closure; set to where the jaw is on enable
        self._gripper_rate = 0  # steps/s of the gripper's last segment (the card's r_prev)
        self._unconfirmed = False  # the last period's exchange got no answer: the card's queue end is unknown
        self._unanswered: tuple[int, Command] | None = None  # (seq, command) of the last request given up on
        self._write_timeouts = 0  # in a row
        # joint counts of the MOVE given up on since the last STATUS: most likely queued (a slow answer, not a
        # lost request), so a late period's `planned` includes them; the next STATUS says for sure
        self._pending: np.ndarray | None = None
        self._lead = 1  # periods of still segment queued when a real-time card restarts from rest
        self._streaming = False  # a MOVE has been answered since enable (a dry queue now is an underrun)
        self._late_read = False  # this period's exchange was late: read() returns the last STATUS
        self._status_bytes = FRAME_OVERHEAD + 16  # a STATUS reply's length on the wire, updated from replies
        self.link.budget = config.late_budget

    @classmethod
    def from_config(cls, entry: Mapping[str, Any], device: str) -> PulseCardDriver:
        """Factory used by `drivers.make_driver`."""
        return cls(PulseCardConfig.from_mapping(entry, source=f"pulse_card driver for {device}"), device)

    @property
    def has_gripper(self) -> bool:
        """True when the configuration has a [driver.gripper] table."""
        return self.config.gripper is not None

    def describe(self) -> dict[str, Any]:
        """Driver, device, the card's axes by name, and the card's identity."""
        info = super().describe()
        info["axes"] = list(self.config.axis_names)
        if self.identity is not None:
            info.update(
                model=self.identity.model,
                serial_number=self.identity.serial_number,
                firmware_version=f"{self.identity.firmware_version >> 8}.{self.identity.firmware_version & 0xFF}",
                lockstep=self.identity.lockstep,
            )
        return info

    @property
    def status(self) -> Status | None:
        """The last STATUS the card sent (device units), for diagnostics."""
        return self._status

    # --- transport ---------------------------------------------------------------------
    def _send(self, data: bytes, per_period: bool = False) -> None:
        """Write one frame. In a per-period exchange one write timeout (the host not scheduled for longer
        than the write timeout: pyserial's clock ran out, the bytes may well have gone) is that try's
        failure, answered or not like any other; a second in a row, or any other error, is the port gone."""
        assert self._port is not None
        try:
            self._port.write(data)
            self._write_timeouts = 0
        except serial.SerialTimeoutException as exc:
            self._write_timeouts += 1
            if not per_period or self._write_timeouts > 1:
                raise DeviceDisconnected(self.device, f"pulse card unplugged or port closed ({exc})") from exc
            _log.warning("%s: write timeout in a per-period exchange; the reply decides", self.device)
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(self.device, f"pulse card unplugged or port closed ({exc})") from exc

    def _receive_until(self, seq: int, deadline: float) -> Frame | None:
        assert self._port is not None
        read = self._read_fd if self._fd_reads else self._read_port
        parser = self._parser
        while True:
            chunk = read(deadline)
            if chunk is None:
                return None
            if not chunk:
                continue
            before = parser.crc_errors
            frames = parser.feed(chunk)
            if parser.crc_errors != before:
                self.counters.host_crc_errors += parser.crc_errors - before
            for frame in frames:
                if frame.seq == seq:
                    return frame
                self.counters.stale_replies += 1

    def _read_port(self, deadline: float) -> bytes | None:
        """What the port has, or its first bytes by `deadline`; None once the deadline has passed with none in
        (a reply already in, a thread held up past the deadline, is still taken); b"" to look again."""
        port = self._port
        assert port is not None
        remaining = deadline - time.monotonic()
        try:
            waiting = port.in_waiting
            if remaining <= 0 and not waiting:
                return None
            if remaining > 0 and abs(port.timeout - remaining) > _READ_POLL_S:
                port.timeout = remaining  # a read ends on the try's deadline, not on reply_timeout
            return port.read(waiting if remaining <= 0 else max(1, waiting))
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(self.device, f"pulse card unplugged or port closed ({exc})") from exc

    def _read_fd(self, deadline: float) -> bytes | None:
        """`_read_port` for a port read off its file descriptor (`_reads_its_fd`): one os.read of whatever has
        come in, and only when nothing has, a select until `deadline`. pyserial's errors, as its read finds them:
        a read that fails, or one that brings nothing although select said the port was ready (a hung-up tty;
        pyserial's VMIN 0 makes an empty read the answer of a port with nothing in, too)."""
        port = self._port
        assert port is not None
        fd = port.fd
        if fd is None:
            raise DeviceDisconnected(self.device, f"pulse card unplugged or port closed ({_NOT_OPEN})")
        ready: list[int] = []
        while True:
            try:
                chunk = os.read(fd, _READ_CHUNK)  # never blocks: pyserial opens the fd non-blocking, VMIN 0
            except BlockingIOError:
                chunk = b""
            except OSError as exc:
                raise DeviceDisconnected(self.device,
                                         f"pulse card unplugged or port closed (read failed: {exc})") from exc
            if chunk:
                return chunk
            if ready:
                raise DeviceDisconnected(self.device, f"pulse card unplugged or port closed ({_NO_DATA})")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                ready, _, _ = select.select([fd], [], [], remaining)  # then read again
            except (OSError, ValueError) as exc:
                raise DeviceDisconnected(self.device,
                                         f"pulse card unplugged or port closed (read failed: {exc})") from exc

    def try_timeout(self, request_bytes: int) -> float:
        """How long one try of a per-period exchange waits [s]: `_WIRE_TIMES_PER_TRY` wire times of the
        request and a STATUS reply at the configured baud rate (10 bits a byte), at least
        `_MIN_TRY_TIMEOUT`, at most `reply_timeout`."""
        wire = (request_bytes + self._status_bytes) * 10 / self.config.baudrate
        return min(self.config.reply_timeout, max(_MIN_TRY_TIMEOUT, _WIRE_TIMES_PER_TRY * wire))

    def _request(self, cmd: Command, payload: bytes = b"", retries: int | None = None) -> bytes:
        """Send one request, resend it on silence, and return the ACK payload (DeviceTimeout after
        1 + `retries` tries of `reply_timeout`)."""
        reply = self._exchange(cmd, payload, retries=retries)
        assert reply is not None
        return reply

    def _period_request(self, cmd: Command, payload: bytes, deadline: float) -> bytes | None:
        """A per-period request to a real-time card: tries of `try_timeout` until `deadline` (at least
        one); the ACK payload, or None when no answer came in time (the caller counts a late period)."""
        return self._exchange(cmd, payload, deadline=deadline)

    def _exchange(self, cmd: Command, payload: bytes, retries: int | None = None,
                  deadline: float | None = None) -> bytes | None:
        if self._port is None:
            raise DeviceDisconnected(self.device, "port is not open")
        tries = 1 + (self.config.retries if retries is None else retries)
        self._status_fresh = False  # any exchange may change the card's state
        self._seq = (self._seq + 1) & 0xFF
        seq = self._seq
        frame = encode_frame(seq, cmd, payload)
        timeout = self.config.reply_timeout if deadline is None else self.try_timeout(len(frame))
        self.counters.requests += 1
        reply: Frame | None = None
        attempt = 0
        while attempt < tries if deadline is None else (attempt == 0 or time.monotonic() < deadline):
            if attempt:
                self.counters.retransmits += 1
                self.link.retry()
                self._parser.reset()
                _log.debug("%s: no reply to %s seq %d, resending (try %d)", self.device, cmd.name, seq, attempt + 1)
            self._send(frame, per_period=deadline is not None)
            attempt += 1
            reply = self._receive_until(seq, time.monotonic() + timeout)
            if reply is not None:
                break
        if reply is None:
            self._parser.reset()  # a damaged LEN must not hold the next request's reply in a partial frame
            if deadline is not None:
                self._unanswered = (seq, cmd)
                return None
            raise DeviceTimeout(
                self.device,
                f"pulse card did not answer {cmd.name} (seq {seq}) after {tries} tries of "
                f"{self.config.reply_timeout * 1e3:.0f} ms",
            )
        if reply.cmd == cmd | ACK_BIT:  # an ACK: what `_reply_payload` returns, without the call
            return reply.payload
        return self._reply_payload(cmd, reply)

    def _reply_payload(self, cmd: Command, reply: Frame) -> bytes:
        """The ACK payload of `reply` to `cmd` (a NAK or another code raised)."""
        if reply.cmd == NAK:
            self.counters.naks += 1
            self._raise_nak(cmd, reply.payload)
        if reply.cmd != cmd | ACK_BIT:
            expected = cmd | ACK_BIT
            raise ProtocolError(self.device, f"reply code 0x{reply.cmd:02X} to {cmd.name}, expected 0x{expected:02X}")
        return reply.payload

    def _raise_nak(self, cmd: Command, payload: bytes) -> None:
        if len(payload) != 2:
            raise ProtocolError(self.device, f"malformed NAK to {cmd.name}: {payload.hex()}")
        try:
            reason = NakReason(payload[1]).name
        except ValueError:
            reason = f"reason {payload[1]}"
        if payload[1] == NakReason.FAULTED and cmd != Command.STATUS:
            status = self._poll_status()
            faults = self._fault_names(status)
            raise DeviceFault(self.device, f"pulse card refused {cmd.name}: fault {', '.join(faults)} latched", faults)
        raise ProtocolError(self.device, f"pulse card refused {cmd.name}: {reason}")

    def _decode_status(self, payload: bytes, cmd: Command) -> Status:
        try:
            status = Status.decode(payload)
        except ValueError as exc:
            raise ProtocolError(self.device, f"bad STATUS in reply to {cmd.name}: {exc}") from exc
        if len(status.axes) < self._n_axes:
            raise ProtocolError(self.device, f"STATUS has {len(status.axes)} axes, need {self._n_axes}")
        self._status = status
        self._status_host_time = time.monotonic()
        self._status_bytes = FRAME_OVERHEAD + len(payload)
        self._pending = None
        self.counters.card_crc_errors = status.crc_errors
        self.counters.card_duplicates = status.duplicates
        self._advance_clock(status.card_time_us)
        return status

    def _poll_status(self) -> Status:
        return self._decode_status(self._request(Command.STATUS), Command.STATUS)

    def _advance_clock(self, raw_us: int) -> None:
        if self._clock_last is not None:
            self._clock_base += (raw_us - self._clock_last) & 0xFFFFFFFF
        else:
            self._clock_base = raw_us
        self._clock_last = raw_us

    def _fault_names(self, status: Status) -> tuple[str, ...]:
        if not status.faults:
            return ()
        names = []
        for fault in bit_names(status.faults, Fault):
            if fault in ("stall", "limit") and status.fault_axes:
                axes = [name for i, name in enumerate(self.config.axis_names) if status.fault_axes >> i & 1]
                names.append(f"{fault} ({', '.join(axes)})")
            else:
                names.append(fault)
        return tuple(names)

    def _check_faults(self, status: Status) -> None:
        if status.faults:
            faults = self._fault_names(status)
            raise DeviceFault(self.device, f"pulse card latched fault {', '.join(faults)}", faults)

    # --- lifecycle hooks ---------------------------------------------------------------
    def _on_open(self) -> None:
        self._port = open_serial(self.device, self.config.baudrate, self.config.reply_timeout)
        self._fd_reads = _reads_its_fd(self._port)
        try:
            self._port.reset_input_buffer()
            self.identity = self._identify()
        except BaseException:
            self._port.close()
            self._port = None
            raise

    def _identify(self) -> Identity:
        try:
            identity = Identity.decode(self._request(Command.IDENTIFY))
        except ValueError as exc:
            raise ProtocolError(self.device, f"bad IDENTIFY reply: {exc}") from exc
        if identity.protocol_version != PROTOCOL_VERSION:
            raise ProtocolError(
                self.device, f"card speaks protocol v{identity.protocol_version}, driver v{PROTOCOL_VERSION}"
            )
        if identity.n_axes != self._n_axes:
            # MOVE carries one count per card axis and ENABLE needs every axis configured, so the
            # configuration must name exactly the card's axes (joints, then the gripper)
            gripper = f" and a gripper ({self._n_axes} axes)" if self.has_gripper else " and no gripper"
            raise ProtocolError(self.device,
                                f"card has {identity.n_axes} axes, config names {len(self.joints)} joints{gripper}")
        return identity

    def _on_configure(self) -> None:
        for axis_config in self.config.axis_configs():
            self._request(Command.CONFIG_AXIS, axis_config.encode())
        if self.config.zero_on_configure:
            self._request(Command.ZERO, encode_zero((1 << self._n_axes) - 1))
        self._poll_status()

    def _on_enable(self) -> None:
        # A lockstep card (an emulated bench's) runs each segment to its end as it is queued: between two
        # requests nothing moves, so host silence is no hazard there, only the host's speed (a loaded
        # machine, a first model load), and its wall-clock watchdog would stop a healthy run. Off.
        lockstep = self.identity is not None and self.identity.lockstep
        watchdog_ms = 0 if lockstep else min(65535, round(self.config.watchdog * 1000))
        self._request(Command.ENABLE, encode_enable(True, watchdog_ms))
        status = self._poll_status()
        self._check_faults(status)
        self._residual[:] = 0.0
        self._lead, self._streaming, self._unconfirmed, self._unanswered = 1, False, False, None
        self._hold_gripper(status)

    def _hold_gripper(self, status: Status) -> None:
        """Make where the jaw is now its target, from rest: enabling or stopping never moves it."""
        self._gripper_rate = 0
        gripper = self.config.gripper
        if gripper is not None:
            self._gripper_target = gripper.closure(status.axes[len(self.joints)].planned)

    def _on_disable(self) -> None:
        self._request(Command.ENABLE, encode_enable(False, 0))

    def _on_stop(self) -> None:
        self._ramp_down()
        status = self._decode_status(self._request(Command.STOP), Command.STOP)
        self._hold_gripper(status)
        self._request(Command.ENABLE, encode_enable(False, 0))

    def _ramp_down(self) -> None:
        """Decelerate every axis at its max acceleration until it is below its start rate.

        The gripper decelerates like a joint but never past its target: a stop leaves the jaw
        where it was going or short of it, never opening it (what it holds stays held). A
        real-time card executes one segment per period, so the ramp is sent at that pace (sent
        back to back it would overfill the card's queue and be refused with QUEUE_FULL).
        """
        assert self._status is not None
        period_us = self._last_period_us
        t = period_us / 1e6
        realtime = self.identity is not None and not self.identity.lockstep
        pacer = Pacer(t) if realtime else None
        rates = [a.rate for a in self._status.axes[: self._n_axes]]
        cfg = self.config.axis_configs()
        for _ in range(_MAX_RAMP_SEGMENTS):
            if all(abs(r) <= c.min_rate for r, c in zip(rates, cfg, strict=True)):
                return
            rates = [
                int(math.copysign(max(abs(r) - c.max_accel * t, 0.0), r))
                for r, c in zip(rates, cfg, strict=True)
            ]
            counts = [int(r * t) for r in rates]
            if self.has_gripper:
                counts[-1] = self._gripper_ramp_count(counts[-1])
                rates[-1] = int(counts[-1] / t)
            if pacer is not None:
                pacer.wait()
            status = self._decode_status(self._request(Command.MOVE, encode_move(period_us, counts)), Command.MOVE)
            self._check_faults(status)

    def _gripper_ramp_count(self, count: int) -> int:
        """A ramp-down count for the gripper, cut so that the jaw does not pass its target."""
        gripper = self.config.gripper
        assert gripper is not None and self._status is not None and self._gripper_target is not None
        remaining = gripper.target_steps(self._gripper_target) - self._status.axes[len(self.joints)].planned
        if count == 0 or remaining == 0 or (count > 0) != (remaining > 0):
            return 0
        return int(math.copysign(min(abs(count), abs(remaining)), count))

    def _on_emergency_stop(self) -> None:
        self._request(Command.ESTOP, retries=1)

    def _on_recover(self) -> None:
        self._request(Command.CLEAR_FAULT)
        self._check_faults(self._poll_status())

    def _on_close(self) -> None:
        if self._port is None:
            return
        try:
            if self._status is not None and self._status.flags & Flag.ENABLED:
                self._request(Command.ENABLE, encode_enable(False, 0), retries=0)
        except Exception:  # closing must not fail because the card is gone
            pass
        finally:
            self._port.close()
            self._port = None

    # --- per period --------------------------------------------------------------------
    def zero(self) -> None:
        """Declare the current pose the home pose: every axis's counter (the gripper's too) becomes 0."""
        self._require_connected()
        self._guarded(lambda: self._request(Command.ZERO, encode_zero((1 << self._n_axes) - 1)))
        status = self._guarded(self._poll_status)
        if self._gripper_target is not None:
            self._hold_gripper(status)

    def _require_connected(self) -> None:
        if self._port is None:
            raise DeviceDisconnected(self.device, "port is not open")

    def step_targets(self, targets: np.ndarray) -> np.ndarray:
        """Absolute step targets for joint targets [rad] (round half to even)."""
        return np.rint((targets - self._home) / self._step_angle).astype(np.int64)

    def _write(self, targets: np.ndarray, period: float, gripper: float | None) -> None:
        assert self._status is not None
        period_us = round(period * 1e6)
        if not 1 <= period_us <= 0xFFFFFFFF:
            raise ProtocolError(self.device, f"period {period} s does not fit the card's u32 microseconds")
        realtime = self.identity is not None and not self.identity.lockstep
        # only a real-time card's exchange is bounded by the period (a lockstep card's request keeps its tries)
        deadline = time.monotonic() + _PERIOD_SHARE * period if realtime else math.inf
        self._late_read = False
        if gripper is not None:
            self._gripper_target = gripper
        if realtime and self._unconfirmed:
            # the last MOVE got no answer in its period: its answer may still come (a slow link), else it may
            # or may not be queued, so ask where the queue ends
            if not self._late_answer(deadline):
                reply = self._period_request(Command.STATUS, b"", deadline)
                if reply is None:
                    self._late("no answer to STATUS after an unanswered MOVE")
                    return
                self._decode_status(reply, Command.STATUS)
            self._unconfirmed = False
        status = self._status
        if realtime and self.identity is not None and status.queue_depth >= self.identity.queue_capacity:
            self._late(f"card queue full ({status.queue_depth} of {self.identity.queue_capacity} segments): "
                       "MOVE held back")
            return
        # step_targets and the counts from where the queue ends, per joint in Python ints (np.rint and round
        # both round half to even; the int64 differences are exact)
        values = targets.tolist()
        n_target = [round((t - h) / q) for t, h, q in zip(values, self._home_list, self._step_list, strict=True)]
        counts = [n - a.planned for n, a in zip(n_target, status.axes[: len(n_target)], strict=True)]
        if max(counts) > _I32_MAX or min(counts) < -_I32_MAX:  # max(map(abs, counts)) > _I32_MAX
            raise ProtocolError(self.device, "step count does not fit the card's i32")
        if self._gripper_axis is not None:  # has_gripper
            if realtime and status.queue_depth == 0:
                self._gripper_rate = 0  # the queue ran dry: the jaw motor has stopped
            counts.append(self._gripper_count(period_us))
        self._residual = np.array([t - (h + n * q) for t, h, n, q in
                                   zip(values, self._home_list, n_target, self._step_list, strict=True)])
        self._last_period_us = period_us
        if realtime and status.queue_depth == 0:
            # A real-time card idles when its queue runs dry, and restarts from rest under its
            # acceleration limit (each joint cut by its own ratio: the tool leaves its path). Starting
            # from rest, queue a still segment of `_lead` periods first, so that every MOVE lands
            # behind the one executing: the lead absorbs that much lateness. One period at first; each
            # time the queue runs dry again while streaming, one more (up to `_MAX_LEAD`).
            if self._streaming:
                self._lead = min(self._lead + 1, _MAX_LEAD)
            still = self._period_request(Command.MOVE, encode_move(self._lead * period_us, [0] * len(counts)),
                                         deadline)
            if still is None:
                self._unconfirmed = True
                self._late("no answer to the still MOVE that restarts an idle card")
                return
            self._decode_status(still, Command.MOVE)
        move = self._move_layout.pack(period_us, *counts)  # encode_move: one count per card axis
        # `_period_request` on a real-time card, `_request` on a lockstep one (which never returns None)
        payload = self._exchange(Command.MOVE, move, deadline=deadline if realtime else None)
        if payload is None:
            self._unconfirmed = True
            self._pending = np.array(counts[: len(self.joints)], dtype=np.int64)
            self._late(f"no answer to MOVE within {_PERIOD_SHARE * period * 1e3:.0f} ms "
                       f"(tries of {self.try_timeout(len(move) + FRAME_OVERHEAD) * 1e3:.1f} ms)")
            return
        status = self._decode_status(payload, Command.MOVE)
        self._streaming = True
        if realtime and status.queue_depth < 2:
            self.counters.queue_underruns += 1
        self._status_fresh = True
        self.link.on_time()
        if status.faults:  # `_check_faults`, called only when it raises
            self._check_faults(status)

    def _late_answer(self, deadline: float) -> bool:
        """The answer to the last unanswered request, if it has come since (a slow link, not a lost frame):
        decoded, and True. It is waited for a try at most, and never past `deadline`."""
        if self._unanswered is None:
            return False
        seq, cmd = self._unanswered
        self._unanswered = None
        wait = min(self.try_timeout(FRAME_OVERHEAD), max(0.0, deadline - time.monotonic()))
        reply = self._receive_until(seq, time.monotonic() + wait)
        if reply is None:
            return False
        self._decode_status(self._reply_payload(cmd, reply), cmd)
        self.link.answered()
        return True

    def _late(self, why: str) -> None:
        """A late period: counted (a DeviceTimeout past the budget); read() returns the last STATUS."""
        self._late_read = True
        self.link.late(why)

    def _gripper_count(self, period_us: int) -> int:
        """This period's gripper steps toward its closure target; remembers the segment's rate."""
        assert self._jaw_ends is not None and self._status is not None and self._gripper_target is not None
        # `config.gripper.target_steps(target)`, on the jaw ends kept at construction
        target = jaw_position(self._jaw_ends[0], self._jaw_ends[1], self._gripper_target)
        remaining = target - self._status.axes[self._n_joints].planned
        assert self._gripper_axis is not None
        count = steps_toward(remaining, self._gripper_rate, self._gripper_axis, period_us)
        self._gripper_rate = int(math.copysign(abs(count) * 1_000_000 // period_us, count)) if count else 0
        return count

    def _read(self) -> JointState:
        # The STATUS that came back with this period's MOVE is the measurement, as long as
        # nothing happened since: no other exchange, and (on a real-time card) still recent.
        lockstep = self.identity is not None and self.identity.lockstep
        if self._late_read and self._status is not None:
            self._late_read = False  # this period's exchange was late: the last STATUS stands
        elif self._status is None or not self._status_fresh:
            self._poll_status()
        elif not lockstep and time.monotonic() - self._status_host_time > _STATUS_MAX_AGE:
            # a real-time card's STATUS from this period's MOVE, grown old: a fresher one if it comes in
            # time, else the MOVE's stands (the period's exchange did complete)
            share = _PERIOD_SHARE * self._last_period_us / 1e6
            reply = self._period_request(Command.STATUS, b"", time.monotonic() + share)
            if reply is not None:
                self._decode_status(reply, Command.STATUS)
        self._status_fresh = False
        status = self._status
        assert status is not None
        axes = status.axes[: self._n_joints]
        # home + steps x step angle per joint, as numpy's element-wise int64 -> float64 products and sums give it
        home, step = self._home_list, self._step_list
        if self._pending is None:
            planned = np.array([h + a.planned * q for h, a, q in zip(home, axes, step, strict=True)])
        else:  # a late period: where the queue ends if the unanswered MOVE landed
            steps = [a.planned + d for a, d in zip(axes, self._pending.tolist(), strict=True)]
            planned = np.array([h + n * q for h, n, q in zip(home, steps, step, strict=True)])
        jaw = self._jaw_ends  # `config.gripper.closure(...)` on the jaw ends kept at construction
        return JointState(
            stamp=self._clock_base / 1e6,
            host_time=self._status_host_time,
            positions=np.array([h + a.position * q for h, a, q in zip(home, axes, step, strict=True)]),
            planned=planned,
            velocities=np.array([a.rate * q for a, q in zip(axes, step, strict=True)]),
            faults=self._fault_names(status) if status.faults else (),
            residual=self._residual.copy(),
            flags=bit_names(status.flags, Flag),
            gripper=None if jaw is None else jaw_closure(jaw[0], jaw[1], status.axes[self._n_joints].position,
                                                         clip=False),
        )
