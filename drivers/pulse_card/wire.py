"""Host side of the pulse-card wire protocol (docs/pulse_card_protocol.md): frames and payloads.

Pure bytes in, bytes out: no I/O here, so every rule of the spec can be tested directly.
"""

from __future__ import annotations

import enum
import functools
import struct
from dataclasses import dataclass

import anycrc

SOF = 0x7E
MAX_LEN = 255
FRAME_OVERHEAD = 6  # SOF, LEN, SEQ, CMD + 2 CRC bytes
NAK = 0x7F
ACK_BIT = 0x80

_CRC = anycrc.Model("CRC16-IBM-3740")


def crc16(data: bytes) -> int:
    """CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF, no reflection, no final XOR)."""
    return _CRC.calc(data)


class Command(enum.IntEnum):
    """Request codes, host to card."""

    IDENTIFY = 0x01
    CONFIG_AXIS = 0x02
    ENABLE = 0x03
    MOVE = 0x10
    MOVE_TO = 0x11
    STATUS = 0x20
    ZERO = 0x30
    CLEAR_FAULT = 0x31
    ESTOP = 0x32
    STOP = 0x33


class NakReason(enum.IntEnum):
    """Why the card refused a request."""

    UNKNOWN_COMMAND = 1
    BAD_LENGTH = 2
    BAD_AXIS = 3
    BAD_VALUE = 4
    NOT_CONFIGURED = 5
    NOT_ENABLED = 6
    FAULTED = 7
    QUEUE_FULL = 8
    BUSY = 9


class Flag(enum.IntFlag):
    """STATUS state flags."""

    ENABLED = 1 << 0
    MOVING = 1 << 1
    RATE_LIMITED = 1 << 2
    ACCEL_LIMITED = 1 << 3
    TRUNCATED = 1 << 4
    CONFIGURED = 1 << 5
    LOCKSTEP = 1 << 6


class Fault(enum.IntFlag):
    """STATUS latched fault bits."""

    WATCHDOG = 1 << 0
    ESTOP = 1 << 1
    STALL = 1 << 2
    LIMIT = 1 << 3
    DRIVER = 1 << 4


@functools.lru_cache(maxsize=256)
def bit_names(value: int, kind: type[enum.IntFlag]) -> tuple[str, ...]:
    """Names of the bits set in `value`, lower case, lowest bit first; unknown bits as bitN."""
    names = [m.name.lower() for m in kind if m.name and value & m.value]
    known = 0
    for m in kind:
        known |= m.value
    names += [f"bit{i}" for i in range(16) if value & ~known & (1 << i)]
    return tuple(names)


def encode_frame(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    """One frame: SOF, LEN, SEQ, CMD, PAYLOAD, CRC (big-endian) over LEN..PAYLOAD."""
    if not 0 <= seq <= 255 or not 0 <= cmd <= 255:
        raise ValueError(f"seq {seq} and cmd {cmd} must be bytes")
    if len(payload) > MAX_LEN - 2:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_LEN - 2}")
    body = bytes((len(payload) + 2, seq, cmd)) + payload
    return bytes((SOF,)) + body + _CRC.calc(body).to_bytes(2, "big")  # `crc16`, in line


@dataclass(frozen=True)
class Frame:
    """A decoded frame."""

    seq: int
    cmd: int
    payload: bytes


class FrameParser:
    """Stream decoder for frames: feed bytes, get complete frames; never raises.

    Implements the receiver rules of spec section 2 except the inter-byte timeout, which
    the host does not need: it drops its buffer when a reply times out (`reset`).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.discarded_bytes = 0

    def reset(self) -> None:
        """Forget any partial frame."""
        self.discarded_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes and return every frame they complete, in order."""
        size = len(data)
        if not self._buf and size >= FRAME_OVERHEAD and data[0] == SOF and size == 4 + data[1] >= 6:
            # the common case, one whole frame and nothing buffered: what the loop below makes of it, if its
            # CRC is good (else the loop takes it)
            body = bytes(data[1:-2])
            if _CRC.calc(body) == int.from_bytes(data[-2:], "big"):  # `crc16`, in line
                return [Frame(seq=body[1], cmd=body[2], payload=body[3:])]
        self._buf += data
        frames: list[Frame] = []
        buf = self._buf
        while True:
            start = buf.find(SOF)
            if start < 0:
                self.discarded_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.discarded_bytes += start
                del buf[:start]
            if len(buf) < 2:
                break
            length = buf[1]
            if length < 2:
                self.discarded_bytes += 1
                del buf[:1]
                continue
            end = 4 + length
            if len(buf) < end:
                break
            body = bytes(buf[1 : end - 2])
            if crc16(body) != int.from_bytes(buf[end - 2 : end], "big"):
                self.crc_errors += 1
                self.discarded_bytes += 1
                del buf[:1]
                continue
            frames.append(Frame(seq=body[1], cmd=body[2], payload=body[3:]))
            del buf[:end]
        return frames


# --- payloads --------------------------------------------------------------------------

_IDENTITY = struct.Struct("<BBBBHI16s")
_AXIS_CONFIG = struct.Struct("<BBHHHHIIIIii")
_ENABLE = struct.Struct("<BH")
_STATUS_HEAD = struct.Struct("<IHHBBHH")
_AXIS_STATUS = struct.Struct("<iiii")


@dataclass(frozen=True)
class Identity:
    """IDENTIFY reply."""

    protocol_version: int
    n_axes: int
    queue_capacity: int
    lockstep: bool
    firmware_version: int
    serial_number: int
    model: str

    @classmethod
    def decode(cls, payload: bytes) -> Identity:
        """Parse an IDENTITY payload; raises ValueError on a wrong length."""
        if len(payload) != _IDENTITY.size:
            raise ValueError(f"IDENTITY payload is {len(payload)} bytes, expected {_IDENTITY.size}")
        ver, n, cap, mode, fw, serial, model = _IDENTITY.unpack(payload)
        return cls(ver, n, cap, mode == 1, fw, serial, model.rstrip(b"\0").decode("ascii", "replace"))


@dataclass(frozen=True)
class AxisConfig:
    """CONFIG_AXIS request, in the card's units."""

    axis: int
    invert_dir: bool
    steps_per_rev: int
    microsteps: int
    gear_num: int
    gear_den: int
    max_rate: int
    max_accel: int
    min_rate: int
    stall_threshold: int
    limit_min: int
    limit_max: int

    def encode(self) -> bytes:
        """The 34-byte AXIS_CONFIG payload."""
        return _AXIS_CONFIG.pack(
            self.axis, 1 if self.invert_dir else 0, self.steps_per_rev, self.microsteps,
            self.gear_num, self.gear_den, self.max_rate, self.max_accel, self.min_rate,
            self.stall_threshold, self.limit_min, self.limit_max,
        )


def encode_enable(enable: bool, watchdog_ms: int) -> bytes:
    """ENABLE payload."""
    return _ENABLE.pack(1 if enable else 0, watchdog_ms)


@functools.cache
def move_layout(n_axes: int) -> struct.Struct:
    """The MOVE / MOVE_TO payload of `n_axes` axes as one layout: `move_layout(n).pack(period_us, *counts)` is
    `encode_move(period_us, counts)` for n counts (a caller that sends many keeps it)."""
    return struct.Struct(f"<I{n_axes}i")


def encode_move(period_us: int, counts: list[int]) -> bytes:
    """MOVE / MOVE_TO payload: period then one i32 per axis."""
    return move_layout(len(counts)).pack(period_us, *counts)


def encode_zero(axis_mask: int) -> bytes:
    """ZERO payload."""
    return bytes((axis_mask & 0xFF,))


@dataclass(frozen=True)
class AxisStatus:
    """Per-axis part of STATUS, in steps and steps/s."""

    position: int
    planned: int
    encoder: int
    rate: int


@dataclass(frozen=True)
class Status:
    """STATUS reply (also the reply of MOVE, MOVE_TO and STOP)."""

    card_time_us: int
    flags: int
    faults: int
    fault_axes: int
    queue_depth: int
    crc_errors: int
    duplicates: int
    axes: tuple[AxisStatus, ...]

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        """Parse a STATUS payload; raises ValueError on a malformed length.

        The Status and its AxisStatus are filled in field by field, the way pickle rebuilds a dataclass instance
        (`object.__new__`, then its `__dict__`): the objects their __init__ makes of the same values, without a
        frozen __init__'s `object.__setattr__` per field, which cost more than the rest of a period's decoding.
        """
        head = _STATUS_HEAD.size
        rest = len(payload) - head
        if rest < 0 or rest % _AXIS_STATUS.size:
            raise ValueError(f"STATUS payload of {len(payload)} bytes is not 14 + 16 x n_axes")
        new = object.__new__
        axes: list[AxisStatus] = []
        append = axes.append
        for counters in _AXIS_STATUS.iter_unpack(memoryview(payload)[head:]):
            axis = new(AxisStatus)
            fields = axis.__dict__
            fields["position"], fields["planned"], fields["encoder"], fields["rate"] = counters
            append(axis)
        status = new(cls)
        fields = status.__dict__
        (fields["card_time_us"], fields["flags"], fields["faults"], fields["fault_axes"], fields["queue_depth"],
         fields["crc_errors"], fields["duplicates"]) = _STATUS_HEAD.unpack_from(payload)
        fields["axes"] = tuple(axes)
        return status
