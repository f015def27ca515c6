"""The pulse card's device logic (spec sections 3-6), pure: no I/O, no threads, no clock.

Every entry point takes the wall-clock time ``now`` (seconds, any monotonic origin) so the
card is deterministic under test. Lockstep mode executes each MOVE completely on arrival
and advances the card clock by its period; real-time mode runs queued segments back to
back on the wall clock (``card clock = now - epoch``) as :meth:`PulseCard.advance` is
called. The watchdog always runs on the wall clock.

All segment arithmetic is on Python ints, exactly as section 5 writes it. Pulse timing
inside a segment (pulse ``k`` of ``|n|`` at ``T * (k + 0.5) / |n|``) uses exact fractions,
so a stall or a limit switch stops an axis on the exact pulse, and the other axes at the
exact instant.

Readings of the spec where it is silent (also listed in the hand-over report):

- STALL and DRIVER faults stop all axes, flush the queue and de-energise, like WATCHDOG
  and ESTOP. LIMIT stops only its axis (a soft limit already ends the segment on the limit).
- Every fault leaves the card running no pulses on the faulted axis; CLEAR_FAULT always
  leaves the card disabled (and so with an empty queue).
- MOVE, MOVE_TO and ENABLE 1 require every axis to be configured (NOT_CONFIGURED).
- A MOVE that asks for motion towards a closed limit switch is NAKed BAD_VALUE.
- ``r_prev`` is the rate of the previously queued segment; in real time it is 0 again once
  the queue has run dry (the motor stopped), as the spec says.
- A soft limit on an axis already outside its range lets it move back, never further out.
- Every answered request except IDENTIFY (ACK or NAK) is remembered for duplicate detection.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import NamedTuple

from sim_backends.pulse_card.messages import (
    ACK_BIT,
    AXIS_CONFIG_LEN,
    ENABLE_LEN,
    MODEL_LEN,
    NAK,
    AxisConfig,
    AxisStatus,
    Cmd,
    Fault,
    Flag,
    Identity,
    Nak,
    Status,
    move_len,
    move_struct,
    nak_payload,
    pack_status,
    unpack_enable,
    unpack_move,
)

MODES = ("lockstep", "realtime")
"""Accepted values of ``mode``."""
QUEUE_CAPACITY = 16
FIRMWARE_VERSION = 0x0102
"""1.2, as in the published IDENTITY vector."""
DEFAULT_SERIAL = 0xC0FFEE
DEFAULT_MODEL = "HIL-PULSECARD"
MAX_AXES = 8
US_PER_S = 1_000_000
_SEGMENT_FLAGS = Flag.RATE_LIMITED | Flag.ACCEL_LIMITED | Flag.TRUNCATED
# the flag bits as plain ints, for the per-segment arithmetic (an IntFlag operation is a Python call)
_RATE_LIMITED = int(Flag.RATE_LIMITED)
_ACCEL_LIMITED = int(Flag.ACCEL_LIMITED)
_TRUNCATED = int(Flag.TRUNCATED)
_ENABLED = int(Flag.ENABLED)
_MOVING = int(Flag.MOVING)
_CONFIGURED = int(Flag.CONFIGURED)
_LOCKSTEP = int(Flag.LOCKSTEP)
_SEGMENT_BITS = int(_SEGMENT_FLAGS)


def parse_mode(mode: str) -> bool:
    """Return True for ``"lockstep"``, False for ``"realtime"``; ValueError otherwise."""
    if mode not in MODES:
        raise ValueError(f"pulse card mode must be 'lockstep' or 'realtime', got {mode!r}")
    return mode == "lockstep"


def _sign(value: int) -> int:
    return (value > 0) - (value < 0)


def _pulses_due(count: int, period_us: int, t_us: Fraction | int, *, strict: bool) -> int:
    """How many of ``count`` evenly spread pulses fall at or before (strict: before) t_us.

    Pulse k is at ``T * (k + 0.5) / count``, i.e. at or before t when ``k <= x`` with
    ``x = (2 t count - T) / (2 T)``.
    """
    if count <= 0:
        return 0
    t_num, t_den = (t_us, 1) if isinstance(t_us, int) else (t_us.numerator, t_us.denominator)
    num = 2 * count * t_num - period_us * t_den  # x = num / den, in exact integers
    den = 2 * period_us * t_den
    due = -(-num // den) if strict else num // den + 1
    return max(0, min(count, due))


class _AxisTerms(NamedTuple):
    """The terms of section 5 steps 1-4 that depend only on an axis's configuration and the period ``t``."""

    config: AxisConfig
    max_rate_t: int
    """``max_rate * t``: the rate limit's bound on ``|n| * 10^6``."""
    max_rate_n: int
    """``max_rate * t // 10^6``: the count the rate limit cuts to."""
    accel_n: int
    """``max_accel * t // 10^6``: what the acceleration limit adds to the previous rate."""
    min_rate: int
    min_rate_t: int
    """``min_rate * t``: the truncation's bound on ``|n| * 10^6``."""
    soft_limits: bool

    @classmethod
    def of(cls, cfg: AxisConfig, t: int) -> _AxisTerms:
        """The terms of `cfg` over a segment of ``t`` microseconds."""
        return cls(cfg, cfg.max_rate * t, cfg.max_rate * t // US_PER_S, cfg.max_accel * t // US_PER_S, cfg.min_rate,
                   cfg.min_rate * t, cfg.soft_limits)


class _Refused(Exception):
    """Raised inside a command handler to answer with a NAK."""

    def __init__(self, reason: Nak) -> None:
        super().__init__(reason.name)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply: the request's SEQ, the reply code and its payload."""

    seq: int
    code: int
    payload: bytes = b""


@dataclass(slots=True)
class LimitSwitch:
    """A hardware limit switch on the motor side: closed at or beyond ``at_motor``."""

    at_motor: int
    direction: int

    def closed(self, motor: int) -> bool:
        """True when the motor's physical position is at or beyond the switch."""
        return motor >= self.at_motor if self.direction > 0 else motor <= self.at_motor


@dataclass(slots=True)
class Axis:
    """One axis: its configuration, counters and the emulated motor behind it.

    ``motor`` is the motor's physical position in steps (never zeroed); the encoder counts
    it from the last ZERO, so ``encoder = motor - encoder_zero``.
    """

    config: AxisConfig | None = None
    position: int = 0
    planned: int = 0
    motor: int = 0
    encoder_zero: int = 0
    rate: int = 0
    last_rate: int = 0
    stalled: bool = False
    switch: LimitSwitch | None = None

    @property
    def encoder(self) -> int:
        """The encoder counter: the motor's real position since the last ZERO."""
        return self.motor - self.encoder_zero


@dataclass(slots=True)
class Segment:
    """A queued segment: effective signed counts over ``period_us`` from ``start_us``."""

    period_us: int
    counts: list[int]
    rates: list[int]
    start_us: int
    done: list[int]

    def has_pulses(self) -> bool:
        """True while some axis still has pulses to emit."""
        return any(abs(c) > d for c, d in zip(self.counts, self.done, strict=True))


class PulseCard:
    """The emulated card's logic; feed it requests with :meth:`handle`.

    Public state for tests (read it, do not write it): ``axes`` (per-axis counters and
    config), ``enabled``, ``faults``, ``fault_axes``, ``queue``, ``clock_us``,
    ``duplicates``, ``link_errors``, ``watchdog_ms``.
    """

    def __init__(
        self,
        n_axes: int = 5,
        *,
        mode: str = "lockstep",
        serial_number: int = DEFAULT_SERIAL,
        model: str = DEFAULT_MODEL,
        firmware_version: int = FIRMWARE_VERSION,
        queue_capacity: int = QUEUE_CAPACITY,
        epoch: float = 0.0,
    ) -> None:
        """Power the card on at wall time ``epoch`` (seconds); ValueError on bad arguments."""
        if not 1 <= n_axes <= MAX_AXES:
            raise ValueError(f"n_axes must be 1..{MAX_AXES}, got {n_axes}")
        if not 1 <= queue_capacity <= 0xFF:
            raise ValueError(f"queue_capacity must be 1..255, got {queue_capacity}")
        if not 0 <= serial_number <= 0xFFFF_FFFF:
            raise ValueError(f"serial_number must fit in u32, got {serial_number}")
        if not 0 <= firmware_version <= 0xFFFF:
            raise ValueError(f"firmware_version must fit in u16, got {firmware_version}")
        if not model.isascii() or len(model) > MODEL_LEN:
            raise ValueError(f"model must be ASCII of at most {MODEL_LEN} chars, got {model!r}")
        self.n_axes = n_axes
        self.lockstep = parse_mode(mode)
        self.identity = Identity(
            n_axes=n_axes,
            queue_capacity=queue_capacity,
            lockstep=self.lockstep,
            firmware_version=firmware_version,
            serial_number=serial_number,
            model=model,
        )
        self.queue_capacity = queue_capacity
        self.axes = [Axis() for _ in range(n_axes)]
        self._all_configured = False  # `configured` once it is True (an axis is never unconfigured again)
        self._terms: list[_AxisTerms | None] = [None] * n_axes  # `_limit`'s per-axis terms of `_terms_period`
        self._terms_period = 0
        self.enabled = False
        self.watchdog_ms = 0
        self.faults = 0
        self.fault_axes = 0
        self.segment_flags = 0
        self.queue: deque[Segment] = deque()
        self.epoch = epoch
        self.clock_us = 0
        self.last_rx = epoch
        self.duplicates = 0
        self.link_errors = 0
        self._last_request: tuple[int, int, bytes] | None = None
        self._last_reply: Reply | None = None
        self._handlers: dict[int, tuple[int | None, Callable[[bytes, float], bytes]]] = {
            Cmd.CONFIG_AXIS: (AXIS_CONFIG_LEN, self._config_axis),
            Cmd.ENABLE: (ENABLE_LEN, self._enable),
            Cmd.MOVE: (move_len(n_axes), self._move),
            Cmd.MOVE_TO: (move_len(n_axes), self._move_to),
            Cmd.STATUS: (0, self._status),
            Cmd.ZERO: (1, self._zero),
            Cmd.CLEAR_FAULT: (0, self._clear_fault),
            Cmd.ESTOP: (0, self._estop),
            Cmd.STOP: (0, self._stop),
        }

    # ----------------------------------------------------------------- requests

    def handle(self, seq: int, cmd: int, payload: bytes, now: float) -> Reply:
        """Execute one CRC-valid request received at ``now``; return its one reply.

        Runs the clock up to ``now`` first (so an expired watchdog fires before the
        request is seen), then feeds the watchdog and applies duplicate detection.
        """
        self.advance(now)
        self.last_rx = now
        payload = bytes(payload)
        if cmd == Cmd.IDENTIFY:
            self._last_request = None
            self._last_reply = None
            if payload:
                return Reply(seq, NAK, nak_payload(cmd, Nak.BAD_LENGTH))
            return Reply(seq, cmd | ACK_BIT, self.identity.pack())
        key = (seq, cmd, payload)
        if key == self._last_request and self._last_reply is not None:
            self.duplicates += 1
            return self._last_reply
        reply = Reply(seq, *self._execute(cmd, payload, now))
        self._last_request = key
        self._last_reply = reply
        return reply

    def _execute(self, cmd: int, payload: bytes, now: float) -> tuple[int, bytes]:
        entry = self._handlers.get(cmd)
        if entry is None:
            return NAK, nak_payload(cmd, Nak.UNKNOWN_COMMAND)
        length, handler = entry
        if length is not None and len(payload) != length:
            return NAK, nak_payload(cmd, Nak.BAD_LENGTH)
        try:
            return cmd | ACK_BIT, handler(payload, now)
        except _Refused as refused:
            return NAK, nak_payload(cmd, refused.reason)

    def _config_axis(self, payload: bytes, now: float) -> bytes:
        cfg = AxisConfig.unpack(payload)
        if cfg.axis >= self.n_axes:
            raise _Refused(Nak.BAD_AXIS)
        ms = cfg.microsteps
        if (
            cfg.steps_per_rev == 0
            or not 1 <= ms <= 256
            or ms & (ms - 1)
            or cfg.gear_num == 0
            or cfg.gear_den == 0
            or cfg.max_rate == 0
            or cfg.min_rate > cfg.max_rate
            or cfg.limit_min > cfg.limit_max
        ):
            raise _Refused(Nak.BAD_VALUE)
        if self._axis_moving(cfg.axis):
            raise _Refused(Nak.BUSY)
        self.axes[cfg.axis].config = cfg
        return b""

    def _enable(self, payload: bytes, now: float) -> bytes:
        enable, watchdog_ms = unpack_enable(payload)
        if enable not in (0, 1):
            raise _Refused(Nak.BAD_VALUE)
        if enable:
            if self.faults:
                raise _Refused(Nak.FAULTED)
            if not (self._all_configured or self.configured):
                raise _Refused(Nak.NOT_CONFIGURED)
            self.enabled = True
            self.watchdog_ms = watchdog_ms
        else:
            self._deenergise()
        return b""

    def _move(self, payload: bytes, now: float) -> bytes:
        period_us, *counts = move_struct(self.n_axes).unpack(payload)  # unpack_move, without its tuple
        self._check_can_move(period_us)
        self._queue_segment(period_us, counts)
        return self._status_payload()

    def _move_to(self, payload: bytes, now: float) -> bytes:
        period_us, targets = unpack_move(payload, self.n_axes)
        self._check_can_move(period_us)
        counts = [t - ax.planned for t, ax in zip(targets, self.axes, strict=True)]
        self._queue_segment(period_us, counts)
        return self._status_payload()

    def _status(self, payload: bytes, now: float) -> bytes:
        return self._status_payload()

    def _zero(self, payload: bytes, now: float) -> bytes:
        mask = payload[0]
        if mask >> self.n_axes:
            raise _Refused(Nak.BAD_AXIS)
        chosen = [i for i in range(self.n_axes) if mask >> i & 1]
        if any(self.axes[i].config is None for i in chosen):
            raise _Refused(Nak.NOT_CONFIGURED)
        if any(self._axis_moving(i) for i in chosen):
            raise _Refused(Nak.BUSY)
        for i in chosen:
            ax = self.axes[i]
            ax.position = 0
            ax.planned = 0
            ax.encoder_zero = ax.motor
        return b""

    def _clear_fault(self, payload: bytes, now: float) -> bytes:
        self.faults = 0
        self.fault_axes = 0
        self._deenergise()
        return b""

    def _estop(self, payload: bytes, now: float) -> bytes:
        self._latch(Fault.ESTOP)
        self._deenergise()
        return b""

    def _stop(self, payload: bytes, now: float) -> bytes:
        self._halt()
        return self._status_payload()

    # ----------------------------------------------------------------- segments

    def _check_can_move(self, period_us: int) -> None:
        if self.faults:
            raise _Refused(Nak.FAULTED)
        if not (self._all_configured or self.configured):
            raise _Refused(Nak.NOT_CONFIGURED)
        if not self.enabled:
            raise _Refused(Nak.NOT_ENABLED)
        if period_us == 0:
            raise _Refused(Nak.BAD_VALUE)
        if len(self.queue) >= self.queue_capacity:
            raise _Refused(Nak.QUEUE_FULL)

    def _queue_segment(self, period_us: int, requested: list[int]) -> None:
        for ax, n in zip(self.axes, requested, strict=True):
            sw = ax.switch
            if n and sw is not None and sw.closed(ax.motor) and _sign(n) == sw.direction:
                raise _Refused(Nak.BAD_VALUE)
        counts, rates = self._limit(period_us, requested)
        if self.queue:
            last = self.queue[-1]
            start_us = last.start_us + last.period_us
        else:
            start_us = self.clock_us
        seg = Segment(period_us, counts, rates, start_us, [0] * self.n_axes)
        self.queue.append(seg)
        for ax, n in zip(self.axes, counts, strict=True):
            ax.planned += n
        if self.lockstep:
            self._execute_until(start_us + period_us)
            self.clock_us = start_us + period_us

    def _limit(self, period_us: int, requested: list[int]) -> tuple[list[int], list[int]]:
        """Apply section 5 steps 1-4 per axis; return effective counts and signed rates."""
        t = period_us
        flags = 0
        counts = [0] * self.n_axes  # filled in by index: no append call per axis
        rates = [0] * self.n_axes
        if self._terms_period != t:
            self._terms = [None] * self.n_axes
            self._terms_period = t
        terms = self._terms
        for i, (ax, n) in enumerate(zip(self.axes, requested, strict=True)):
            cfg = ax.config
            assert cfg is not None  # _check_can_move ensured every axis is configured
            term = terms[i]
            if term is None or term[0] is not cfg:  # the axis's terms of this period, once per configuration
                term = terms[i] = _AxisTerms.of(cfg, t)
            if not n:  # nothing asked: what steps 1-4 make of 0 (no limit, no flag, no fault, rate 0)
                ax.last_rate = 0
                continue
            _, max_rate_t, max_rate_n, accel_n, min_rate, min_rate_t, soft = term
            s = 1 if n > 0 else -1
            mag = n if n > 0 else -n
            if mag * US_PER_S > max_rate_t:  # 1. rate limit
                mag = max_rate_n
                flags |= _RATE_LIMITED
            last = ax.last_rate
            same_dir = last == 0 or (last > 0) - (last < 0) == s
            r_prev = (last if last >= 0 else -last) if same_dir else 0
            r_allow = (r_prev if r_prev > min_rate else min_rate) + accel_n
            if mag * US_PER_S > r_allow * t:  # 2. acceleration limit
                mag = r_allow * t // US_PER_S
                flags |= _ACCEL_LIMITED
            if 0 < mag * US_PER_S < min_rate_t:  # 3. minimum-rate truncation
                mag = 0
                flags |= _TRUNCATED
            n = s * mag
            if soft:  # 4. soft limits
                end = ax.planned + n
                if n > 0 and end > cfg.limit_max:
                    n = max(0, cfg.limit_max - ax.planned)
                    self._latch(Fault.LIMIT, i)
                elif n < 0 and end < cfg.limit_min:
                    n = min(0, cfg.limit_min - ax.planned)
                    self._latch(Fault.LIMIT, i)
            rate = n * US_PER_S // t if n >= 0 else -(-n * US_PER_S // t)
            ax.last_rate = rate
            counts[i] = n
            rates[i] = rate
        self.segment_flags = flags
        return counts, rates

    def _execute_until(self, t_us: int) -> None:
        """Emit every pulse due by card time ``t_us``; retire finished segments."""
        while self.queue:
            seg = self.queue[0]
            for ax, rate in zip(self.axes, seg.rates, strict=True):
                ax.rate = rate
            elapsed = min(t_us - seg.start_us, seg.period_us)
            if elapsed < 0:
                break
            self._run_segment(seg, elapsed)
            if not self.queue or self.queue[0] is not seg or elapsed < seg.period_us:
                break
            self.queue.popleft()
        if not self.queue and not self.lockstep:
            # The queue ran dry: the motors have stopped, so the next segment starts from rest.
            for ax in self.axes:
                ax.rate = 0
                ax.last_rate = 0

    def _run_segment(self, seg: Segment, elapsed_us: int) -> None:
        """Emit ``seg``'s pulses up to ``elapsed_us`` into it, stopping on faults exactly."""
        period = seg.period_us
        axes, counts, done = self.axes, seg.counts, seg.done
        for _ in range(self.n_axes + 1):  # each pass stops one axis or ends: bounded
            if elapsed_us >= period:  # the whole segment: every pulse is due (what _pulses_due gives)
                due = [c if c >= 0 else -c for c in counts]
            else:
                due = [_pulses_due(abs(c), period, elapsed_us, strict=False) for c in counts]
            first: tuple[Fraction, int, Fault] | None = None
            for i, count in enumerate(counts):
                if done[i] >= due[i]:
                    continue
                ax = axes[i]
                if not ax.stalled and ax.switch is None:
                    # what _first_event finds then: a stall only, and only if the counters already disagree
                    cfg = ax.config
                    threshold = cfg.stall_threshold if cfg is not None else 0
                    if threshold <= 0 or abs(ax.position - ax.motor + ax.encoder_zero) <= threshold:
                        continue
                event = self._first_event(i, _sign(count))
                if event is None:
                    continue
                k = seg.done[i] + event[0] - 1  # index of the pulse that trips the fault
                if k >= due[i]:
                    continue
                t_event = Fraction((2 * k + 1) * period, 2 * abs(count))
                if first is None or t_event < first[0]:
                    first = (t_event, i, event[1])
            if first is None:
                for i, count in enumerate(counts):
                    pulses = due[i] - done[i]
                    if pulses > 0:  # _emit, in line
                        ax = axes[i]
                        step = pulses if count > 0 else -pulses
                        ax.position += step
                        if not ax.stalled:
                            ax.motor += step
                        done[i] = due[i]
                return
            t_event, culprit, fault = first
            for i, count in enumerate(seg.counts):
                target = _pulses_due(abs(count), period, t_event, strict=i != culprit)
                target = max(target, seg.done[i])
                self._emit(i, _sign(count), target - seg.done[i])
                seg.done[i] = target
            if fault == Fault.STALL:
                self._latch(Fault.STALL, culprit)
                self._deenergise()
                return
            self._latch(Fault.LIMIT, culprit)
            self._stop_axis(culprit)

    def _first_event(self, i: int, s: int) -> tuple[int, Fault] | None:
        """Pulses (>= 1) axis ``i`` moving in direction ``s`` emits until a fault trips."""
        if s == 0:
            return None
        ax = self.axes[i]
        cfg = ax.config
        events: list[tuple[int, Fault]] = []
        threshold = cfg.stall_threshold if cfg is not None else 0
        if threshold > 0:
            diff = ax.position - ax.encoder
            if not ax.stalled:
                if abs(diff) > threshold:
                    events.append((1, Fault.STALL))
            elif s * diff >= 0:
                events.append((max(1, threshold - abs(diff) + 1), Fault.STALL))
            elif abs(diff) - 1 > threshold:
                events.append((1, Fault.STALL))
            else:
                events.append((abs(diff) + threshold + 1, Fault.STALL))
        sw = ax.switch
        if sw is not None and not ax.stalled and s == sw.direction:
            events.append((max(1, (sw.at_motor - ax.motor) * s), Fault.LIMIT))
        return min(events, key=lambda e: e[0]) if events else None

    def _emit(self, i: int, s: int, pulses: int) -> None:
        if pulses <= 0:
            return
        ax = self.axes[i]
        ax.position += s * pulses
        if not ax.stalled:
            ax.motor += s * pulses

    def _stop_axis(self, i: int) -> None:
        """Stop axis ``i`` at once: drop its remaining pulses in every queued segment."""
        for seg in self.queue:
            seg.counts[i] = _sign(seg.counts[i]) * seg.done[i]
            seg.rates[i] = 0
        ax = self.axes[i]
        ax.rate = 0
        ax.last_rate = 0
        ax.planned = ax.position

    def _halt(self) -> None:
        """Flush the queue and end the current segment at once (STOP)."""
        self.queue.clear()
        for ax in self.axes:
            ax.rate = 0
            ax.last_rate = 0
            ax.planned = ax.position

    def _deenergise(self) -> None:
        self._halt()
        self.enabled = False

    def _latch(self, fault: Fault, axis: int | None = None) -> None:
        self.faults |= fault
        if axis is not None:
            self.fault_axes |= 1 << axis

    def _axis_moving(self, i: int) -> bool:
        return any(abs(seg.counts[i]) > seg.done[i] for seg in self.queue)

    # ----------------------------------------------------------------- clock

    def _wall_us(self, now: float) -> int:
        return max(0, math.floor((now - self.epoch) * US_PER_S))

    def advance(self, now: float) -> None:
        """Run the card up to wall time ``now``: the watchdog, and in real time the queue."""
        if self.enabled and self.watchdog_ms > 0:
            expiry = self.last_rx + self.watchdog_ms / 1000
            if now > expiry:
                if not self.lockstep:
                    self._execute_until(max(self.clock_us, self._wall_us(expiry)))
                self._latch(Fault.WATCHDOG)
                self._deenergise()
        if not self.lockstep:
            self.clock_us = max(self.clock_us, self._wall_us(now))
            self._execute_until(self.clock_us)

    # ----------------------------------------------------------------- state

    @property
    def configured(self) -> bool:
        """True when every axis has been configured.

        Once True it stays True (CONFIG_AXIS replaces a configuration, nothing removes one), so it is kept: the
        per-request checks read `_all_configured` first and ask the axes only while it is False."""
        if not self._all_configured:
            self._all_configured = all(ax.config is not None for ax in self.axes)
        return self._all_configured

    def _status_flags(self) -> int:
        flags = self.segment_flags & _SEGMENT_BITS
        if self.enabled:
            flags |= _ENABLED
        for seg in self.queue:
            if seg.has_pulses():
                flags |= _MOVING
                break
        if self._all_configured or self.configured:
            flags |= _CONFIGURED
        if self.lockstep:
            flags |= _LOCKSTEP
        return int(flags)

    def _status_payload(self) -> bytes:
        """`status().pack()`, without building the Status."""
        counters: list[int] = []
        for a in self.axes:
            counters += (a.position, a.planned, a.motor - a.encoder_zero, a.rate)
        return pack_status(self.clock_us, self._status_flags(), self.faults, self.fault_axes, len(self.queue),
                           self.link_errors, self.duplicates, counters, self.n_axes)

    def status(self) -> Status:
        """The STATUS payload as of the last :meth:`advance` / :meth:`handle`."""
        return Status(
            card_time_us=self.clock_us,
            flags=self._status_flags(),
            faults=self.faults,
            fault_axes=self.fault_axes,
            queue_depth=len(self.queue),
            crc_errors=self.link_errors,
            duplicates=self.duplicates,
            axes=tuple(AxisStatus(a.position, a.planned, a.encoder, a.rate) for a in self.axes),
        )

    def count_link_errors(self, count: int = 1) -> None:
        """Add frames dropped for a bad CRC or a framing error (STATUS ``crc_errors``)."""
        self.link_errors += count

    # ----------------------------------------------------------------- fault injection

    def _check_axis(self, axis: int) -> Axis:
        if not 0 <= axis < self.n_axes:
            raise ValueError(f"axis must be 0..{self.n_axes - 1}, got {axis}")
        return self.axes[axis]

    def stall_axis(self, axis: int, stalled: bool = True) -> None:
        """Stall (or free) a motor: its pulses are counted but the motor does not move."""
        self._check_axis(axis).stalled = stalled

    def set_limit_switch(self, axis: int, at_steps: int, direction: int = +1) -> None:
        """Fit a limit switch at encoder position ``at_steps``, closing when the motor
        reaches it moving in ``direction`` (+1 or -1). A switch already closed trips now.
        """
        if direction not in (-1, 1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        ax = self._check_axis(axis)
        ax.switch = LimitSwitch(at_motor=at_steps + ax.encoder_zero, direction=direction)
        if ax.switch.closed(ax.motor):
            self._latch(Fault.LIMIT, axis)
            self._stop_axis(axis)

    def clear_limit_switch(self, axis: int) -> None:
        """Remove the limit switch of ``axis``."""
        self._check_axis(axis).switch = None

    def driver_fault(self) -> None:
        """A stepper driver reports over-temperature/over-current: latch DRIVER, stop all."""
        self._latch(Fault.DRIVER)
        self._deenergise()
