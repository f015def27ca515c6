"""The emulated pulse card served on a real pseudo-terminal, in a daemon thread.

A host opens :attr:`PulseCardEmulator.device_path` with pyserial like ``/dev/ttyUSB0``.
The thread reads with a ~1 ms timeout, feeds the receiver state machine with
``time.monotonic()``, passes good frames through the :class:`FaultPlan` to the
:class:`PulseCard`, sends replies (through the plan too) and runs the card's clock and
watchdog. A lock guards the card, so tests may inspect ground truth and inject faults
while the host talks to it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from sim_backends.pty_server import PtyServer
from sim_backends.pulse_card.card import DEFAULT_MODEL, DEFAULT_SERIAL, QUEUE_CAPACITY, PulseCard, parse_mode
from sim_backends.pulse_card.faults import FaultPlan
from sim_backends.pulse_card.receiver import Frame, Receiver, encode_frame


@dataclass(frozen=True, slots=True)
class EmulatorStats:
    """A snapshot of the emulator's counters."""

    rx_frames: int
    """Frames received with a good CRC (before receive faults are injected)."""
    replies_sent: int
    """Replies written to the port (after transmit faults)."""
    crc_errors: int
    """Frames dropped for a bad CRC, including injected receive corruptions."""
    framing_errors: int
    """Frames dropped by the 5 ms inter-byte timeout, including injected ones."""
    duplicates: int
    """Retransmits the card recognised."""
    dropped_rx: int
    dropped_tx: int
    corrupted_rx: int
    corrupted_tx: int
    ignored_silent: int
    """Good frames ignored because the card was silent."""


STARVED_S = 0.05
"""A gap between two reads of the server thread longer than this [s] (it reads every millisecond) means
the thread was not scheduled: see `_serve_bytes`."""
LOCKSTEP_IDLE_POLL_S = 0.01
"""How long a lockstep card's read waits for the host [s]: nothing runs between its requests but the
watchdog (checked again on each request's arrival), so it need not wake every millisecond."""


class PulseCardEmulator(PtyServer[FaultPlan]):
    """A :class:`PulseCard` behind a :class:`PtyPort`; ``with PulseCardEmulator() as emu:``."""

    def __init__(
        self,
        *,
        n_axes: int = 5,
        mode: str = "lockstep",
        seed: int = 0,
        faults: FaultPlan | None = None,
        serial_number: int = DEFAULT_SERIAL,
        model: str = DEFAULT_MODEL,
        queue_capacity: int = QUEUE_CAPACITY,
    ) -> None:
        """Create the card and its pty (not yet served; see :meth:`start`).

        ``seed`` seeds the default (fault-free) :class:`FaultPlan` when ``faults`` is None;
        a given plan keeps its own seed. ValueError on a bad ``mode`` or card argument.
        """
        parse_mode(mode)
        super().__init__(faults if faults is not None else FaultPlan(seed=seed))
        self.mode = mode
        self.card = PulseCard(
            n_axes, mode=mode, serial_number=serial_number, model=model, epoch=time.monotonic(),
            queue_capacity=queue_capacity,
        )
        self._receiver = Receiver()
        self._rx_frames = 0
        self._replies_sent = 0
        self._extra_crc = 0
        self._extra_framing = 0
        self._ignored_silent = 0
        self._last_serve = time.monotonic()
        if self.card.lockstep:
            # a lockstep card moves only on MOVEs: between requests there is only the watchdog, which
            # `_process` checks against each request's arrival time before handling it
            self.idle_poll_s = LOCKSTEP_IDLE_POLL_S

    # ----------------------------------------------------------------- fault injection

    def stall_axis(self, axis: int, stalled: bool = True) -> None:
        """Stall (or free) the motor of ``axis``: pulses counted, motor does not move."""
        with self._lock:
            self.card.advance(time.monotonic())
            self.card.stall_axis(axis, stalled)

    def set_limit_switch(self, axis: int, at_steps: int, direction: int = +1) -> None:
        """Fit a limit switch on ``axis`` at encoder position ``at_steps`` in ``direction``."""
        with self._lock:
            self.card.advance(time.monotonic())
            self.card.set_limit_switch(axis, at_steps, direction)

    def trip_limit_switch(self, axis: int) -> None:
        """A limit switch on ``axis`` closes where the motor is now (it trips at once: LIMIT latched)."""
        with self._lock:
            self.card.advance(time.monotonic())
            ax = self.card.axes[axis]
            self.card.set_limit_switch(axis, ax.motor - ax.encoder_zero, +1)

    def clear_limit_switch(self, axis: int) -> None:
        """Remove the limit switch of ``axis``."""
        with self._lock:
            self.card.clear_limit_switch(axis)

    def driver_fault(self) -> None:
        """Latch a DRIVER fault (a stepper driver over-temperature / over-current)."""
        with self._lock:
            self.card.advance(time.monotonic())
            self.card.driver_fault()

    def set_silent(self, silent: bool) -> None:
        """Make the card ignore every byte (still plugged, watchdog running) or answer again."""
        with self._lock:
            self._faults.silent = silent

    @property
    def stats(self) -> EmulatorStats:
        """A consistent snapshot of the counters."""
        with self._lock:
            rx, plan = self._receiver, self._faults
            return EmulatorStats(
                rx_frames=self._rx_frames,
                replies_sent=self._replies_sent,
                crc_errors=rx.crc_errors + self._extra_crc,
                framing_errors=rx.framing_errors + self._extra_framing,
                duplicates=self.card.duplicates,
                dropped_rx=plan.dropped_rx,
                dropped_tx=plan.dropped_tx,
                corrupted_rx=plan.corrupted_rx,
                corrupted_tx=plan.corrupted_tx,
                ignored_silent=self._ignored_silent,
            )

    # ----------------------------------------------------------------- server thread

    thread_name = "pulse-card emulator"

    def _serve_bytes(self, data: bytes) -> None:
        now = time.monotonic()
        if data and now - self._last_serve > STARVED_S:
            # This thread did not run for a while (the machine's load: a real card is never away): the bytes
            # it finds came while it was away, so they feed the watchdog before the card's clock catches up.
            with self._lock:
                self.card.last_rx = max(self.card.last_rx, now)
        self._last_serve = now
        replies = self._process(data, now)
        with self._lock:
            delay = self._faults.take_delay()
        self._send_replies(replies, delay)  # `delay`: an injected late reply

    def _idle_due_s(self) -> float | None:
        """A partial frame in the receiver: its inter-byte timeout must run out (and the bytes after its SOF be
        searched again) even if the host writes nothing more."""
        with self._lock:
            return None if self._receiver.idle else self._receiver.timeout_s * 1.2

    def _process(self, data: bytes, now: float) -> list[bytes]:
        """Feed received bytes to the card; return the reply frames to send."""
        replies: list[bytes] = []
        with self._lock:
            advanced = data and self.card.lockstep
            if advanced:
                self.card.advance(now)  # a watchdog that ran out before these bytes came latches first
            rx = self._receiver
            errors_before = rx.crc_errors + rx.framing_errors
            frames = rx.feed(data, now) if data else rx.poll(now)
            errors = rx.crc_errors + rx.framing_errors - errors_before
            if errors:
                self.card.count_link_errors(errors)
            for frame in frames:
                self._rx_frames += 1
                if self._faults.silent:
                    self._ignored_silent += 1
                    continue
                for good in self._receive_faults(frame, now):
                    reply = self.card.handle(good.seq, good.cmd, good.payload, now)
                    wire = self._faults.on_tx(encode_frame(reply.seq, reply.code, reply.payload))
                    if wire is not None:
                        replies.append(wire)
                        self._replies_sent += 1
            if not advanced:
                # A lockstep card advanced to `now` above has nothing left to run at `now`: its requests only
                # moved `last_rx` on to `now` (a watchdog's expiry only later), and nothing else runs in lockstep.
                self.card.advance(now)
        return replies

    def _receive_faults(self, frame: Frame, now: float) -> list[Frame]:
        """Apply the plan's receive faults; a corrupted frame goes through a fresh receiver."""
        wire = self._faults.on_rx(frame.raw)
        if wire is None:
            return []
        if wire == frame.raw:
            return [frame]
        scratch = Receiver()
        found = scratch.feed(wire, now) + scratch.poll(now + 1.0)
        self._extra_crc += scratch.crc_errors
        self._extra_framing += scratch.framing_errors
        self.card.count_link_errors(scratch.crc_errors + scratch.framing_errors)
        return found
