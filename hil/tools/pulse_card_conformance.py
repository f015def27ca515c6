"""`hil conformance pulse-card DEVICE`: does a card implement docs/pulse_card_protocol.md?

A firmware engineer runs this against a real card (or the emulator) on the bench, arm
attached. It therefore never moves an axis and never energises a driver: it only sends
IDENTIFY, STATUS, ENABLE 0, and requests the spec says the card must refuse without side
effects (an unknown command, a STATUS with a payload, a MOVE of zero counts while disabled),
plus malformed bytes that the receiver must drop (a bad CRC, garbage, half a frame).

Each check sends a fixed, small number of frames and awaits every reply with a deadline of
`reply_timeout`, so a run takes bounded time even against a dead or babbling device. Only
IDENTIFY is resent (it is idempotent); any other retransmit would disturb the card's
duplicate counter, which the checks read.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

import serial

from drivers.errors import DeviceDisconnected
from drivers.pulse_card.wire import (
    ACK_BIT,
    NAK,
    SOF,
    Command,
    Frame,
    FrameParser,
    Identity,
    NakReason,
    Status,
    crc16,
    encode_enable,
    encode_frame,
    encode_move,
)
from drivers.serial_port import open_serial

BAUDRATE = 1_000_000
"""The spec's default rate (section 1)."""
IDENTIFY_TRIES = 4
"""IDENTIFY and up to 3 resends, as the host does (spec section 3)."""
INTER_BYTE_PAUSE_S = 0.020
"""The gap inside the split frame of `inter_byte_timeout`: 4x the card's 5 ms timeout."""
UNKNOWN_CMD = 0x55
MOVE_PERIOD_US = 20_000
_POLL_S = 0.002
"""Read timeout of one poll of the port; a reply deadline overshoots by at most this."""
_WRITE_TIMEOUT_S = 0.5
_SKIPPED_NO_REPLY = "skipped: no IDENTIFY reply"
_SKIPPED_NO_IDENTITY = "skipped: no valid IDENTITY (n_axes unknown)"


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one named check, with a one-line detail."""

    name: str
    passed: bool
    detail: str


class _Failed(Exception):
    """Raised by a check: the card did not conform; the message is the detail."""


def _u16_delta(before: int, after: int) -> int:
    """Increase of a wrapping u16 counter."""
    return (after - before) & 0xFFFF


def _describe(frame: Frame) -> str:
    """A reply in a few words, for details: `NAK [0x20, BAD_LENGTH]`, `code 0xA0 (94 payload bytes)`."""
    if frame.cmd == NAK:
        if len(frame.payload) == 2:
            try:
                reason = NakReason(frame.payload[1]).name
            except ValueError:
                reason = f"reason {frame.payload[1]}"
            return f"NAK [0x{frame.payload[0]:02X}, {reason}]"
        return f"malformed NAK {frame.payload.hex() or '(empty)'}"
    return f"code 0x{frame.cmd:02X} ({len(frame.payload)} payload bytes)"


class _Session:
    """One open port: sends frames, awaits replies with deadlines, hands out SEQ numbers."""

    def __init__(self, port: serial.SerialBase, device: str, reply_timeout: float) -> None:
        self.port = port
        self.device = device
        self.reply_timeout = reply_timeout
        self.parser = FrameParser()
        self.identity: Identity | None = None
        self.identify_answered = False
        self._seq = 0
        self._last_seq: int | None = None

    # --- transport ---------------------------------------------------------------------
    def send(self, data: bytes, seq: int | None = None) -> None:
        """Write raw bytes holding a frame with `seq` (if given); DeviceDisconnected if the port went away."""
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(self.device, f"port failed during the checks ({exc})") from exc
        if seq is not None:
            self._last_seq = seq

    def clean(self) -> None:
        """Forget any late or partial reply, so each check starts from a quiet line."""
        try:
            self.port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(self.device, f"port failed during the checks ({exc})") from exc
        self.parser.reset()

    def collect(self, seq: int | None, timeout: float) -> tuple[Frame | None, list[Frame]]:
        """Read until a frame with `seq` arrives or `timeout` passes (seq None: the whole time).

        Returns the frame awaited (or None) and every other frame that arrived meanwhile.
        """
        deadline = time.monotonic() + timeout
        others: list[Frame] = []
        while time.monotonic() < deadline:
            try:
                chunk = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise DeviceDisconnected(self.device, f"port failed during the checks ({exc})") from exc
            for frame in self.parser.feed(chunk):
                if seq is not None and frame.seq == seq:
                    return frame, others
                others.append(frame)
        return None, others

    def request(self, seq: int, cmd: int, payload: bytes = b"") -> tuple[Frame | None, list[Frame]]:
        """Send one frame on a clean line and await the reply carrying `seq`."""
        self.clean()
        self.send(encode_frame(seq, cmd, payload), seq)
        return self.collect(seq, self.reply_timeout)

    def next_seq(self, *, avoid: tuple[int, ...] = ()) -> int:
        """A new SEQ, never that of the frame sent last (which would make a retransmit)."""
        while True:
            self._seq = (self._seq + 1) & 0xFF
            if self._seq != self._last_seq and self._seq not in avoid:
                return self._seq

    # --- common exchanges --------------------------------------------------------------
    def ack(self, cmd: Command, payload: bytes = b"", seq: int | None = None) -> Frame:
        """Request `cmd` and return its ACK; _Failed on silence, a NAK or a wrong code."""
        seq = self.next_seq() if seq is None else seq
        reply, _ = self.request(seq, cmd, payload)
        if reply is None:
            raise _Failed(f"no reply to {cmd.name} (seq 0x{seq:02X}) within {self.ms} ms")
        if reply.cmd != cmd | ACK_BIT:
            raise _Failed(f"{cmd.name} answered with {_describe(reply)}, expected ACK 0x{cmd | ACK_BIT:02X}")
        return reply

    def status(self) -> Status:
        """One fresh STATUS, decoded; _Failed if it is missing or malformed."""
        reply = self.ack(Command.STATUS)
        try:
            return Status.decode(reply.payload)
        except ValueError as exc:
            raise _Failed(f"malformed STATUS reply: {exc}") from exc

    def n_axes(self) -> int:
        """n_axes from a valid IDENTITY; _Failed (skipped) without one."""
        if self.identity is None:
            raise _Failed(_SKIPPED_NO_IDENTITY)
        return self.identity.n_axes

    @property
    def ms(self) -> str:
        """The reply timeout in milliseconds, for details."""
        return f"{self.reply_timeout * 1e3:g}"


# --- the checks: each returns its pass detail or raises _Failed ----------------------------


def _check_identify(s: _Session) -> str:
    frame = encode_frame(0, Command.IDENTIFY)
    reply: Frame | None = None
    s.clean()
    for _ in range(IDENTIFY_TRIES):
        s.send(frame, 0)
        reply, _ = s.collect(0, s.reply_timeout)
        if reply is not None:
            break
    if reply is None:
        raise _Failed(f"no reply to IDENTIFY in {IDENTIFY_TRIES} tries of {s.ms} ms")
    s.identify_answered = True
    if reply.cmd != Command.IDENTIFY | ACK_BIT:
        raise _Failed(f"IDENTIFY answered with {_describe(reply)}, expected ACK 0x81")
    try:
        ident = Identity.decode(reply.payload)
    except ValueError as exc:
        raise _Failed(str(exc)) from exc
    if ident.protocol_version != 1:
        raise _Failed(f"protocol_version {ident.protocol_version}, expected 1")
    if not 1 <= ident.n_axes <= 8:
        raise _Failed(f"n_axes {ident.n_axes} outside 1..8")
    s.identity = ident
    fw = f"{ident.firmware_version >> 8}.{ident.firmware_version & 0xFF}"
    mode = "lockstep" if ident.lockstep else "real-time"
    return (f"protocol 1, {ident.n_axes} axes, queue {ident.queue_capacity}, {mode}, firmware {fw}, "
            f"serial 0x{ident.serial_number:08X}, model {ident.model!r}")


def _check_status_layout(s: _Session) -> str:
    n = s.n_axes()
    size = len(s.ack(Command.STATUS).payload)
    expected = 14 + 16 * n
    if size != expected:
        raise _Failed(f"STATUS payload is {size} bytes, expected 14 + 16 x {n} = {expected}")
    return f"{size} bytes = 14 + 16 x {n}"


def _corrupted_status(s: _Session) -> tuple[int, bytes]:
    """A STATUS frame with its CRC's last bit flipped and no 0x7E after its SOF.

    Without a 0x7E inside, the card's re-scan after the CRC error finds no false start, so
    it must count exactly one error.
    """
    while True:
        seq = s.next_seq()
        good = encode_frame(seq, Command.STATUS)
        bad = good[:-1] + bytes((good[-1] ^ 0x01,))
        if SOF not in bad[1:]:
            return seq, bad


def _check_crc_rejected(s: _Session) -> str:
    before = s.status()
    seq, bad = _corrupted_status(s)
    s.clean()
    s.send(bad)
    _, replies = s.collect(None, s.reply_timeout)
    if replies:
        raise _Failed(f"a frame with a bad CRC (seq 0x{seq:02X}) was answered: {_describe(replies[0])}")
    after = s.status()
    delta = _u16_delta(before.crc_errors, after.crc_errors)
    if delta != 1:
        raise _Failed(f"not answered, but crc_errors rose by {delta} ({before.crc_errors} -> {after.crc_errors}), "
                      "expected 1")
    return f"not answered within {s.ms} ms; crc_errors {before.crc_errors} -> {after.crc_errors}"


def _resync_garbage() -> bytes:
    """Garbage for `resync_after_garbage`, to be followed at once by a STATUS frame.

    Plain junk (hunted away), two false starts with LEN 0 and 1 (rule 2: dropped, not
    counted), then a lone 0x7E with LEN 3 right before the STATUS: that candidate swallows
    the first five bytes of the STATUS and fails its CRC (rule 3: one CRC error), so the
    card finds the STATUS only if it re-scans from the byte after the bad candidate's 0x7E.
    """
    return bytes((0x00, 0x55, 0xAA, 0xFF, SOF, 0x00, SOF, 0x01, SOF, 0x03))


def _check_resync_after_garbage(s: _Session) -> str:
    before = s.status()
    while True:
        seq = s.next_seq()
        frame = encode_frame(seq, Command.STATUS)
        garbage = _resync_garbage()
        candidate = garbage[-1:] + frame[:5]  # LEN..CRC of the lone SOF's candidate
        if crc16(candidate[:-2]) != int.from_bytes(candidate[-2:], "big"):
            break  # (a 2^-16 chance that the candidate is valid: take the next SEQ)
    s.clean()
    s.send(garbage + frame, seq)
    reply, _ = s.collect(seq, s.reply_timeout)
    if reply is None:
        raise _Failed(f"STATUS (seq 0x{seq:02X}) after garbage not answered within {s.ms} ms")
    if reply.cmd != Command.STATUS | ACK_BIT:
        raise _Failed(f"STATUS after garbage answered with {_describe(reply)}")
    try:
        after = Status.decode(reply.payload)
    except ValueError as exc:
        raise _Failed(f"malformed STATUS reply: {exc}") from exc
    delta = _u16_delta(before.crc_errors, after.crc_errors)
    if delta != 1:
        raise _Failed(f"STATUS answered, but crc_errors rose by {delta}, expected 1 "
                      "(one bad candidate; LEN < 2 false starts are not counted)")
    return (f"STATUS answered; crc_errors {before.crc_errors} -> {after.crc_errors} "
            "(the bad candidate; LEN < 2 false starts not counted)")


def _check_duplicate_detection(s: _Session) -> str:
    seq = s.next_seq()
    first = s.ack(Command.STATUS, seq=seq)
    second = s.ack(Command.STATUS, seq=seq)  # byte-identical frame: a retransmit
    if second != first:
        raise _Failed(f"the retransmitted STATUS (seq 0x{seq:02X}) got a different reply: executed again")
    try:
        d0 = Status.decode(first.payload).duplicates
    except ValueError as exc:
        raise _Failed(f"malformed STATUS reply: {exc}") from exc
    d1 = s.status().duplicates
    if _u16_delta(d0, d1) != 1:
        raise _Failed(f"replies identical, but duplicates went {d0} -> {d1}, expected +1")
    return f"retransmit answered byte for byte; duplicates {d0} -> {d1}"


def _check_seq_echo(s: _Session) -> str:
    seqs = (s.next_seq(avoid=(0x7E, 0xFF)), 0x7E, 0xFF)
    for seq in seqs:
        reply, others = s.request(seq, Command.STATUS)
        if reply is None:
            got = f" (got seq 0x{others[0].seq:02X})" if others else ""
            raise _Failed(f"no reply carrying seq 0x{seq:02X}{got}")
        if reply.cmd != Command.STATUS | ACK_BIT:  # an echoing line carries the SEQ too
            raise _Failed(f"STATUS with seq 0x{seq:02X} answered with {_describe(reply)}, expected ACK 0xA0")
    return "seq " + ", ".join(f"0x{seq:02X}" for seq in seqs) + " echoed"


def _expect_nak(s: _Session, cmd: int, payload: bytes, reasons: tuple[NakReason, ...]) -> NakReason:
    seq = s.next_seq()
    reply, _ = s.request(seq, cmd, payload)
    if reply is None:
        raise _Failed(f"no reply to command 0x{cmd:02X} (seq 0x{seq:02X}) within {s.ms} ms")
    expected = " or ".join(r.name for r in reasons)
    if reply.cmd != NAK or len(reply.payload) != 2 or reply.payload[0] != cmd or reply.payload[1] not in reasons:
        raise _Failed(f"got {_describe(reply)}, expected NAK [0x{cmd:02X}, {expected}]")
    return NakReason(reply.payload[1])


def _check_nak_unknown_command(s: _Session) -> str:
    _expect_nak(s, UNKNOWN_CMD, b"", (NakReason.UNKNOWN_COMMAND,))
    return f"NAK [0x{UNKNOWN_CMD:02X}, UNKNOWN_COMMAND]"


def _check_nak_bad_length(s: _Session) -> str:
    _expect_nak(s, Command.STATUS, b"\x00", (NakReason.BAD_LENGTH,))
    return "STATUS with a 1-byte payload: NAK [0x20, BAD_LENGTH]"


def _check_nak_move_while_disabled(s: _Session) -> str:
    n = s.n_axes()
    s.ack(Command.ENABLE, encode_enable(False, 0))
    allowed = (NakReason.NOT_ENABLED, NakReason.NOT_CONFIGURED, NakReason.FAULTED)
    reason = _expect_nak(s, Command.MOVE, encode_move(MOVE_PERIOD_US, [0] * n), allowed)
    return f"after ENABLE 0, MOVE of zero counts: NAK [0x10, {reason.name}]"


def _check_inter_byte_timeout(s: _Session) -> str:
    # SEQ 0x7E makes the half frame `7E 02 7E`: a card without the timeout takes its third
    # byte for a new SOF whose LEN is the next frame's SOF (126), and so swallows the whole
    # complete STATUS. With any other SEQ, re-scanning after the CRC error (rule 3) would
    # rescue the complete frame and the check could not tell the two cards apart.
    half = encode_frame(0x7E, Command.STATUS)[:3]
    seq = s.next_seq(avoid=(0x7E,))
    s.clean()
    s.send(half)
    time.sleep(INTER_BYTE_PAUSE_S)
    s.send(encode_frame(seq, Command.STATUS), seq)
    reply, others = s.collect(seq, s.reply_timeout)
    if reply is None:
        raise _Failed(f"the complete STATUS (seq 0x{seq:02X}) after half a frame and a "
                      f"{INTER_BYTE_PAUSE_S * 1e3:g} ms pause was not answered (no 5 ms inter-byte timeout?)")
    if others:
        raise _Failed(f"besides the complete STATUS, got {_describe(others[0])} with seq 0x{others[0].seq:02X}")
    if reply.cmd != Command.STATUS | ACK_BIT:
        raise _Failed(f"the complete STATUS was answered with {_describe(reply)}")
    return f"half frame dropped after a {INTER_BYTE_PAUSE_S * 1e3:g} ms pause; the complete STATUS answered"


_CHECKS: tuple[tuple[str, Callable[[_Session], str]], ...] = (
    ("identify", _check_identify),
    ("status_layout", _check_status_layout),
    ("crc_rejected", _check_crc_rejected),
    ("resync_after_garbage", _check_resync_after_garbage),
    ("duplicate_detection", _check_duplicate_detection),
    ("seq_echo", _check_seq_echo),
    ("nak_unknown_command", _check_nak_unknown_command),
    ("nak_bad_length", _check_nak_bad_length),
    ("nak_move_while_disabled", _check_nak_move_while_disabled),
    ("inter_byte_timeout", _check_inter_byte_timeout),
)
CHECK_NAMES: tuple[str, ...] = tuple(name for name, _ in _CHECKS)
"""Every check, in the order it runs."""


def run_conformance(device: str, reply_timeout: float, baudrate: int = BAUDRATE) -> list[CheckResult]:
    """Open `device` (a serial path or pyserial URL) and run every check, in order.

    Raises DeviceDisconnected if the port cannot be opened or fails mid-run. A card that
    does not answer IDENTIFY fails that check and every other one as skipped.
    """
    port = open_serial(device, baudrate, _POLL_S)
    try:
        port.write_timeout = _WRITE_TIMEOUT_S
        session = _Session(port, device, reply_timeout)
        results: list[CheckResult] = []
        for name, check in _CHECKS:
            if results and not session.identify_answered:
                results.append(CheckResult(name, False, _SKIPPED_NO_REPLY))
                continue
            try:
                results.append(CheckResult(name, True, check(session)))
            except _Failed as failed:
                results.append(CheckResult(name, False, str(failed)))
        return results
    finally:
        port.close()


def print_results(results: list[CheckResult], as_json: bool = False, out: TextIO | None = None) -> None:
    """One line per check (`PASS name: detail` / `FAIL name: detail`), then `N passed, M failed`.

    With `as_json`, one JSON object per line instead: {"check", "passed", "detail"} per
    check, then {"passed": N, "failed": M}.
    """
    out = sys.stdout if out is None else out
    passed = sum(r.passed for r in results)
    failed = len(results) - passed
    for r in results:
        if as_json:
            print(json.dumps({"check": r.name, "passed": r.passed, "detail": r.detail}), file=out)
        else:
            print(f"{'PASS' if r.passed else 'FAIL'} {r.name}: {r.detail}", file=out)
    if as_json:
        print(json.dumps({"passed": passed, "failed": failed}), file=out)
    else:
        print(f"{passed} passed, {failed} failed", file=out)


def run_cli(device_kind: str, device: str, reply_timeout: float, as_json: bool, baudrate: int = BAUDRATE) -> int:
    """`hil conformance`: run, print, and return 0 if every check passed, else 1."""
    if device_kind != "pulse-card":  # argparse restricts the choice; this is a safeguard
        raise ValueError(f"no conformance checks for {device_kind!r}")
    results = run_conformance(device, reply_timeout, baudrate)
    print_results(results, as_json)
    return 0 if all(r.passed for r in results) else 1
