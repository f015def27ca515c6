"""Payload layouts of spec section 6: command codes, NAK reasons, flag bits and codecs.

Only byte layouts live here (little-endian, fixed sizes); what the card does with them is
in :mod:`card`. Kept separate so the layouts can be read against the spec's tables.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag

PROTOCOL_VERSION = 1
NAK = 0x7F
"""Reply code of a NAK; its payload is ``u8 request_cmd, u8 reason``."""
ACK_BIT = 0x80
"""An ACK's reply code is ``CMD | ACK_BIT``."""
MODEL_LEN = 16


class Cmd(IntEnum):
    """Request codes (host to card)."""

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


class Nak(IntEnum):
    """NAK reasons."""

    UNKNOWN_COMMAND = 1
    BAD_LENGTH = 2
    BAD_AXIS = 3
    BAD_VALUE = 4
    NOT_CONFIGURED = 5
    NOT_ENABLED = 6
    FAULTED = 7
    QUEUE_FULL = 8
    BUSY = 9


class Flag(IntFlag):
    """STATUS ``flags`` (state, not latched)."""

    ENABLED = 1 << 0
    MOVING = 1 << 1
    RATE_LIMITED = 1 << 2
    ACCEL_LIMITED = 1 << 3
    TRUNCATED = 1 << 4
    CONFIGURED = 1 << 5
    LOCKSTEP = 1 << 6


class Fault(IntFlag):
    """STATUS ``faults`` (latched until CLEAR_FAULT)."""

    WATCHDOG = 1 << 0
    ESTOP = 1 << 1
    STALL = 1 << 2
    LIMIT = 1 << 3
    DRIVER = 1 << 4


_AXIS_CONFIG = struct.Struct("<BBHHHHIIIIii")
_IDENTITY = struct.Struct("<BBBBHI16s")
_STATUS_HEAD = struct.Struct("<IHHBBHH")
_STATUS_AXIS = struct.Struct("<iiii")
_ENABLE = struct.Struct("<BH")
AXIS_CONFIG_LEN = _AXIS_CONFIG.size
IDENTITY_LEN = _IDENTITY.size
ENABLE_LEN = _ENABLE.size
STATUS_HEAD_LEN = _STATUS_HEAD.size
STATUS_AXIS_LEN = _STATUS_AXIS.size


@functools.cache
def status_struct(n_axes: int, wrapped: bool = True) -> struct.Struct:
    """The whole STATUS payload of `n_axes` axes as one layout: the head, then each axis's four counters, as
    u32 (`wrapped`: a counter ``& 0xFFFF_FFFF`` packs to the bytes of its two's-complement i32 wrap) or i32."""
    return struct.Struct(_STATUS_HEAD.format + ("IIII" if wrapped else "iiii") * n_axes)


def pack_status(card_time_us: int, flags: int, faults: int, fault_axes: int, queue_depth: int, crc_errors: int,
                duplicates: int, counters: list[int], n_axes: int) -> bytes:
    """A STATUS payload from its fields and the axes' counters, flat (position, planned, encoder, rate per axis):
    the clock wraps at 2^32, the link counters at 2^16, the axis counters at i32 (the bytes of `Status.pack`)."""
    try:  # nothing to wrap (the common case): packed as they are
        return status_struct(n_axes, False).pack(card_time_us, flags, faults, fault_axes, queue_depth, crc_errors,
                                                 duplicates, *counters)
    except struct.error:
        pass
    return status_struct(n_axes).pack(
        card_time_us & 0xFFFF_FFFF, flags, faults, fault_axes, queue_depth, crc_errors & 0xFFFF,
        duplicates & 0xFFFF, *[c & 0xFFFF_FFFF for c in counters],
    )


def wrap_i32(value: int) -> int:
    """``value`` reduced to a signed 32-bit counter (two's complement wrap)."""
    return (value + 0x8000_0000) % 0x1_0000_0000 - 0x8000_0000


@dataclass(frozen=True, slots=True)
class AxisConfig:
    """AXIS_CONFIG, the 34-byte CONFIG_AXIS request payload."""

    axis: int
    flags: int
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

    @classmethod
    def unpack(cls, payload: bytes) -> AxisConfig:
        """Decode a payload of exactly :data:`AXIS_CONFIG_LEN` bytes."""
        return cls(*_AXIS_CONFIG.unpack(payload))

    def pack(self) -> bytes:
        """Encode as the 34-byte payload."""
        return _AXIS_CONFIG.pack(
            self.axis, self.flags, self.steps_per_rev, self.microsteps, self.gear_num,
            self.gear_den, self.max_rate, self.max_accel, self.min_rate,
            self.stall_threshold, self.limit_min, self.limit_max,
        )  # fmt: skip

    @property
    def invert_dir(self) -> bool:
        """Flags bit 0: the DIR pin is inverted (position counting is unaffected)."""
        return bool(self.flags & 1)

    @property
    def soft_limits(self) -> bool:
        """False when ``limit_min == limit_max == 0`` (soft limits disabled)."""
        return not (self.limit_min == 0 and self.limit_max == 0)


@dataclass(frozen=True, slots=True)
class Identity:
    """IDENTITY, the 26-byte ACK payload of IDENTIFY."""

    n_axes: int
    queue_capacity: int
    lockstep: bool
    firmware_version: int
    serial_number: int
    model: str
    protocol_version: int = PROTOCOL_VERSION

    def pack(self) -> bytes:
        """Encode; ``model`` is ASCII, NUL-padded to 16 bytes (ValueError if longer)."""
        model = self.model.encode("ascii")
        if len(model) > MODEL_LEN:
            raise ValueError(f"model {self.model!r} is longer than {MODEL_LEN} bytes")
        return _IDENTITY.pack(
            self.protocol_version, self.n_axes, self.queue_capacity, int(self.lockstep),
            self.firmware_version, self.serial_number, model,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class AxisStatus:
    """One axis of STATUS: counters in steps, rate in steps/s (signed)."""

    position: int
    planned: int
    encoder: int
    rate: int


@dataclass(frozen=True, slots=True)
class Status:
    """STATUS, the ACK payload of MOVE, MOVE_TO, STATUS and STOP (14 + 16 x n_axes bytes)."""

    card_time_us: int
    flags: int
    faults: int
    fault_axes: int
    queue_depth: int
    crc_errors: int
    duplicates: int
    axes: tuple[AxisStatus, ...]

    def pack(self) -> bytes:
        """Encode; the clock wraps at 2^32, counters at 2^16, axis counters at i32."""
        counters = [c for a in self.axes for c in (a.position, a.planned, a.encoder, a.rate)]
        return pack_status(self.card_time_us, self.flags, self.faults, self.fault_axes, self.queue_depth,
                           self.crc_errors, self.duplicates, counters, len(self.axes))


def unpack_enable(payload: bytes) -> tuple[int, int]:
    """ENABLE request: ``(enable, watchdog_ms)``."""
    enable, watchdog_ms = _ENABLE.unpack(payload)
    return enable, watchdog_ms


def move_len(n_axes: int) -> int:
    """Payload length of MOVE / MOVE_TO for ``n_axes`` axes."""
    return 4 + 4 * n_axes


@functools.cache
def move_struct(n_axes: int) -> struct.Struct:
    """The MOVE / MOVE_TO payload of `n_axes` axes: u32 period, one i32 per axis."""
    return struct.Struct(f"<I{n_axes}i")


def unpack_move(payload: bytes, n_axes: int) -> tuple[int, tuple[int, ...]]:
    """MOVE / MOVE_TO request: ``(period_us, counts)``, one i32 per axis."""
    period_us, *counts = move_struct(n_axes).unpack(payload)
    return period_us, tuple(counts)


def nak_payload(request_cmd: int, reason: int) -> bytes:
    """NAK payload: ``u8 request_cmd, u8 reason``."""
    return bytes((request_cmd & 0xFF, int(reason)))
