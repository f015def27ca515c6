"""Framing, device side (spec section 2): the byte-at-a-time receiver and the frame encoder.

Written the way the card's firmware does it: a state machine fed one byte at a time with
the time of arrival, so the 5 ms inter-byte timeout is explicit and testable without a
clock. Rejected candidates are re-scanned from the byte after their ``0x7E`` (rules 2-4),
so a good frame that followed a corrupted one is not lost. The receiver never raises and
every step consumes input, so it cannot loop forever.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import Enum

import anycrc

SOF = 0x7E
"""Start-of-frame byte."""
MIN_LEN = 2
"""Smallest legal LEN (SEQ + CMD, no payload)."""
MAX_PAYLOAD = 253
"""Largest payload: LEN is one byte and counts SEQ and CMD too."""
INTER_BYTE_TIMEOUT_S = 0.005
"""A frame incomplete for longer than this after its last byte is a framing error."""

_CRC = anycrc.Model("CRC16-IBM-3740")


def crc16(data: bytes) -> int:
    """CRC-16/IBM-3740 of ``data`` (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return int(_CRC.calc(bytes(data)))


def encode_frame(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    """Return the wire frame ``SOF LEN SEQ CMD PAYLOAD CRC`` (CRC big-endian).

    Raises ValueError for a SEQ or CMD outside 0..255 or a payload over 253 bytes.
    """
    if not 0 <= seq <= 0xFF or not 0 <= cmd <= 0xFF:
        raise ValueError(f"seq and cmd must be 0..255, got seq={seq} cmd={cmd}")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((len(payload) + 2, seq, cmd)) + bytes(payload)
    return bytes((SOF,)) + body + _CRC.calc(body).to_bytes(2, "big")  # `crc16`, in line


@dataclass(frozen=True, slots=True)
class Frame:
    """One frame that passed the CRC: its fields and its exact bytes on the wire."""

    seq: int
    cmd: int
    payload: bytes
    raw: bytes


class _State(Enum):
    HUNT = 0
    LEN = 1
    BODY = 2


class Receiver:
    """Receiver state machine of spec section 2, rules 1-4.

    Counters: ``crc_errors`` (rule 3), ``framing_errors`` (rule 4, inter-byte timeout),
    ``short_len`` (rule 2, LEN < 2: discarded, not an error the spec asks to count),
    ``frames`` (good frames delivered).
    """

    def __init__(self, inter_byte_timeout_s: float = INTER_BYTE_TIMEOUT_S) -> None:
        self.timeout_s = inter_byte_timeout_s
        self.frames = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.short_len = 0
        self._state = _State.HUNT
        self._buf = bytearray()
        self._need = 0
        self._last_t = 0.0
        self._replay: deque[int] = deque()

    @property
    def idle(self) -> bool:
        """True while hunting for a SOF with nothing buffered."""
        return self._state is _State.HUNT

    def feed(self, data: bytes, now: float) -> list[Frame]:
        """Feed bytes that arrived at ``now`` (seconds); return the frames they complete."""
        out: list[Frame] = []
        if self._state is not _State.HUNT:  # `_expire` has nothing to do while hunting
            self._expire(now, out)
        start = self._whole_frames(data, now, out)
        for byte in data[start:] if start else data:
            self._replay.append(byte)
            self._drain(now, out)
        return out

    def _whole_frames(self, data: bytes, now: float, out: list[Frame]) -> int:
        """The fast path: complete frames with a good CRC at the start of `data`, taken whole while the
        receiver is hunting with nothing buffered (exactly what the byte machine would make of them: it
        accepts the same bytes as the same frame); how many bytes they took. Anything else (a damaged
        frame, a partial one, noise) is left to the byte machine."""
        at = 0
        size = len(data)
        calc = _CRC.calc  # `crc16`, in line (it takes any bytes-like body)
        while self._state is _State.HUNT and not self._replay and size - at >= 1 + 1 + MIN_LEN + 2:
            length = data[at + 1]
            end = at + 2 + length + 2
            if data[at] != SOF or length < MIN_LEN or end > size:
                break
            body = data[at + 1:end - 2]
            if calc(body) != int.from_bytes(data[end - 2:end], "big"):
                break
            out.append(Frame(seq=body[1], cmd=body[2], payload=bytes(body[3:]), raw=bytes(data[at:end])))
            self.frames += 1
            self._last_t = now
            at = end
        return at

    def poll(self, now: float) -> list[Frame]:
        """Apply the inter-byte timeout with no new byte; return frames found on re-scan."""
        out: list[Frame] = []
        self._expire(now, out)
        return out

    def _expire(self, now: float, out: list[Frame]) -> None:
        # Each expiry discards one SOF and re-scans older bytes, whose last byte arrived
        # at the same _last_t, so a partial frame found inside them expires too.
        while self._state is not _State.HUNT and now - self._last_t > self.timeout_s:
            self.framing_errors += 1
            self._requeue()
            self._drain(self._last_t, out)

    def _requeue(self) -> None:
        """Drop the candidate's SOF; queue every byte after it for re-scan, ahead of the rest."""
        rest = bytes(self._buf[1:])
        self._reset()
        self._replay.extendleft(reversed(rest))

    def _reset(self) -> None:
        self._state = _State.HUNT
        self._buf.clear()
        self._need = 0

    def _drain(self, t: float, out: list[Frame]) -> None:
        while self._replay:
            self._step(self._replay.popleft(), t, out)

    def _step(self, byte: int, t: float, out: list[Frame]) -> None:
        if self._state is _State.HUNT:
            if byte == SOF:
                self._buf.append(byte)
                self._state = _State.LEN
                self._last_t = t
            return
        self._buf.append(byte)
        self._last_t = t
        if self._state is _State.LEN:
            if byte < MIN_LEN:
                self.short_len += 1
                self._requeue()
                return
            self._need = byte + 2
            self._state = _State.BODY
            return
        self._need -= 1
        if self._need > 0:
            return
        body = bytes(self._buf[1:-2])
        received = int.from_bytes(self._buf[-2:], "big")
        if crc16(body) != received:
            self.crc_errors += 1
            self._requeue()
            return
        out.append(Frame(seq=body[1], cmd=body[2], payload=body[3:], raw=bytes(self._buf)))
        self.frames += 1
        self._reset()
