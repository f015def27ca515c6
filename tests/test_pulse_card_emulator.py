"""The emulated pulse card against docs/pulse_card_protocol.md, through a real pty.

Request frames are built here with struct + anycrc (an encoder independent of both the
driver and the emulator) and sent with pyserial, as the host driver will.
"""

from __future__ import annotations

import itertools
import json
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import anycrc
import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_backends.pty_port import PtyPort
from sim_backends.pulse_card import FaultPlan, PulseCard, PulseCardEmulator
from sim_backends.pulse_card.messages import (
    AxisConfig,
    AxisStatus,
    Identity,
    Status,
    nak_payload,
    unpack_enable,
    unpack_move,
)
from sim_backends.pulse_card.receiver import Receiver, crc16, encode_frame
from tests.damaged_streams import chunks, damaged_stream

VECTORS = json.loads(
    (Path(__file__).resolve().parents[1] / "docs" / "pulse_card_vectors.json").read_text()
)
CRC = anycrc.Model("CRC16-IBM-3740")

IDENTIFY, CONFIG_AXIS, ENABLE, MOVE, MOVE_TO = 0x01, 0x02, 0x03, 0x10, 0x11
STATUS, ZERO, CLEAR_FAULT, ESTOP, STOP, NAK = 0x20, 0x30, 0x31, 0x32, 0x33, 0x7F
UNKNOWN_COMMAND, BAD_LENGTH, BAD_AXIS, BAD_VALUE, NOT_CONFIGURED = 1, 2, 3, 4, 5
NOT_ENABLED, FAULTED, QUEUE_FULL, BUSY = 6, 7, 8, 9
F_ENABLED, F_MOVING, F_RATE, F_ACCEL, F_TRUNC, F_CONFIGURED, F_LOCKSTEP = (1 << i for i in range(7))
WATCHDOG, ESTOP_F, STALL, LIMIT, DRIVER = (1 << i for i in range(5))


# --------------------------------------------------------------------------- host side


def frame(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    """An independent frame encoder: SOF LEN SEQ CMD PAYLOAD CRC(big-endian)."""
    body = struct.pack("<BBB", len(payload) + 2, seq, cmd) + payload
    return b"\x7e" + body + struct.pack(">H", CRC.calc(body))


def config(axis: int, **kw: int) -> bytes:
    """An AXIS_CONFIG payload with bench defaults, fields overridable by name."""
    f = dict(
        flags=0, steps_per_rev=200, microsteps=16, gear_num=1, gear_den=1, max_rate=40000,
        max_accel=200000, min_rate=400, stall_threshold=0, limit_min=0, limit_max=0,
    )  # fmt: skip
    f.update(kw)
    return struct.pack(
        "<BBHHHHIIIIii", axis, f["flags"], f["steps_per_rev"], f["microsteps"], f["gear_num"],
        f["gear_den"], f["max_rate"], f["max_accel"], f["min_rate"], f["stall_threshold"],
        f["limit_min"], f["limit_max"],
    )  # fmt: skip


def move(period_us: int, *counts: int) -> bytes:
    return struct.pack(f"<I{len(counts)}i", period_us, *counts)


def decode_status(payload: bytes) -> dict:
    t, flags, faults, fault_axes, depth, crc_errors, dups = struct.unpack_from("<IHHBBHH", payload)
    n = (len(payload) - 14) // 16
    names = ("position", "planned", "encoder", "rate")
    axes = [
        dict(zip(names, struct.unpack_from("<iiii", payload, 14 + 16 * i), strict=True))
        for i in range(n)
    ]
    return dict(
        card_time_us=t, flags=flags, faults=faults, fault_axes=fault_axes, queue_depth=depth,
        crc_errors=crc_errors, duplicates=dups, axes=axes,
    )  # fmt: skip


def parse_frame(raw: bytes) -> tuple[int, int, bytes]:
    """Decode one complete frame (asserting SOF, LEN and CRC): (seq, cmd, payload)."""
    assert raw[0] == 0x7E
    assert raw[1] == len(raw) - 4
    assert CRC.calc(raw[1:-2]) == int.from_bytes(raw[-2:], "big"), "bad reply CRC"
    return raw[2], raw[3], raw[4:-2]


class Host:
    """A minimal host: one request at a time, waits for the reply with the same SEQ."""

    def __init__(self, path: str, timeout: float = 1.0) -> None:
        self.ser = serial.serial_for_url(path, 1_000_000, timeout=timeout)  # a path, or the in-line URL
        self.seq = 0

    def read_reply(self, timeout: float = 1.0) -> bytes | None:
        self.ser.timeout = timeout
        head = self.ser.read(2)
        if len(head) < 2:
            return None
        assert head[0] == 0x7E, head
        rest = self.ser.read(head[1] + 2)
        assert len(rest) == head[1] + 2
        return head + rest

    def send(self, raw: bytes, timeout: float = 1.0) -> tuple[int, int, bytes] | None:
        self.ser.write(raw)
        reply = self.read_reply(timeout)
        return None if reply is None else parse_frame(reply)

    def request(self, cmd: int, payload: bytes = b"") -> tuple[int, bytes]:
        seq, self.seq = self.seq, (self.seq + 1) % 256
        reply = self.send(frame(seq, cmd, payload))
        assert reply is not None, f"no reply to command {cmd:#x}"
        assert reply[0] == seq
        return reply[1], reply[2]

    def ack(self, cmd: int, payload: bytes = b"") -> bytes:
        code, body = self.request(cmd, payload)
        assert code == cmd | 0x80, f"cmd {cmd:#x}: got {code:#x} {body.hex()}"
        return body

    def nak(self, cmd: int, payload: bytes = b"") -> int:
        code, body = self.request(cmd, payload)
        assert code == NAK, f"cmd {cmd:#x} was not NAKed: {code:#x}"
        assert body[0] == cmd
        return body[1]

    def status(self) -> dict:
        return decode_status(self.ack(STATUS))

    def move(self, period_us: int, *counts: int) -> dict:
        return decode_status(self.ack(MOVE, move(period_us, *counts)))

    def close(self) -> None:
        self.ser.close()


@pytest.fixture
def make() -> Iterator:
    """Factory of started emulators with a connected Host; everything is torn down."""
    made: list[tuple[PulseCardEmulator, Host]] = []

    def factory(inline: bool = False, **kwargs: object) -> tuple[PulseCardEmulator, Host]:
        """`inline`: the card answers in the host's thread, opened by its `lockstep://` URL."""
        emu = PulseCardEmulator(**kwargs)
        if inline:
            emu.start_inline()
        else:
            emu.start()
        host = Host(emu.inline_url if inline else emu.device_path)
        made.append((emu, host))
        return emu, host

    yield factory
    for emu, host in made:
        host.close()
        emu.stop()


def ready(make, n_axes: int = 2, watchdog_ms: int = 0, mode: str = "lockstep", inline: bool = False, **cfg: int):
    """An emulator with every axis configured (same config) and enabled."""
    emu, host = make(n_axes=n_axes, mode=mode, inline=inline)
    for axis in range(n_axes):
        host.ack(CONFIG_AXIS, config(axis, **cfg))
    host.ack(ENABLE, struct.pack("<BH", 1, watchdog_ms))
    return emu, host


# --------------------------------------------------------------------------- vectors


def _vectors(direction: str) -> list[dict]:
    return [v for v in VECTORS["frames"] if v["direction"] == direction]


def test_crc_vectors() -> None:
    assert crc16(b"123456789") == 0x29B1
    for vec in VECTORS["crc"]["vectors"]:
        data = bytes.fromhex(vec["input_hex"])
        assert crc16(data) == int(vec["crc"], 16)
        assert CRC.calc(data) == int(vec["crc"], 16)
    # The residue over LEN .. CRC of a good frame is 0 (section 2).
    assert crc16(bytes.fromhex("020001b2dd")) == 0


@pytest.mark.parametrize("vec", _vectors("card_to_host"), ids=lambda v: v["name"])
def test_card_to_host_vectors(vec: dict) -> None:
    raw = bytes.fromhex(vec["frame_hex"])
    seq, cmd, payload = parse_frame(raw)
    assert (seq, cmd, payload.hex()) == (vec["seq"], vec["cmd"], vec["payload_hex"])
    assert encode_frame(seq, cmd, payload) == raw
    fields = vec["fields"]
    if cmd == 0x81:
        pv, n, q, mode, fw, sn, model = struct.unpack("<BBBBHI16s", payload)
        name = model.rstrip(b"\0").decode()
        got = dict(protocol_version=pv, n_axes=n, queue_capacity=q, mode=mode,
                   firmware_version=fw, serial_number=sn, model=name)  # fmt: skip
        assert got == fields
        ident = Identity(n, q, bool(mode), fw, sn, got["model"], protocol_version=pv)
        assert ident.pack() == payload
    elif cmd == 0x90:
        assert decode_status(payload) == fields
        axes = tuple(AxisStatus(**a) for a in fields["axes"])
        status = Status(**{k: v for k, v in fields.items() if k != "axes"}, axes=axes)
        assert status.pack() == payload
    elif cmd == NAK:
        assert dict(request_cmd=payload[0], reason=payload[1]) == fields
        assert nak_payload(fields["request_cmd"], fields["reason"]) == payload
    else:
        assert fields == {} and payload == b""


@pytest.mark.parametrize("vec", _vectors("host_to_card"), ids=lambda v: v["name"])
def test_host_to_card_vectors_accepted_by_receiver(vec: dict) -> None:
    raw = bytes.fromhex(vec["frame_hex"])
    payload = bytes.fromhex(vec["payload_hex"])
    assert frame(vec["seq"], vec["cmd"], payload) == raw
    rx = Receiver()
    found = []
    for i, byte in enumerate(raw):  # one byte at a time, 0.1 ms apart
        found += rx.feed(bytes([byte]), i * 1e-4)
    assert len(found) == 1 and rx.crc_errors == 0 and rx.framing_errors == 0
    got = found[0]
    assert (got.seq, got.cmd, got.payload, got.raw) == (vec["seq"], vec["cmd"], payload, raw)
    fields = vec["fields"]
    if vec["cmd"] == CONFIG_AXIS:
        cfg = AxisConfig.unpack(got.payload)
        assert {k: getattr(cfg, k) for k in fields} == fields
        assert cfg.pack() == payload
    elif vec["cmd"] == ENABLE:
        assert unpack_enable(got.payload) == (fields["enable"], fields["watchdog_ms"])
    elif vec["cmd"] in (MOVE, MOVE_TO):
        period, counts = unpack_move(got.payload, len(fields["counts"]))
        assert (period, list(counts)) == (fields["period_us"], fields["counts"])
    elif vec["cmd"] == ZERO:
        assert got.payload[0] == fields["axis_mask"]
    else:
        assert fields == {} and payload == b""


def test_identify_over_pty_is_the_published_vector(make) -> None:
    _emu, host = make(n_axes=5, serial_number=0xC0FFEE)
    ack = next(v for v in VECTORS["frames"] if v["name"] == "identify_ack")
    host.ser.write(bytes.fromhex("7e020001b2dd"))
    assert host.read_reply() == bytes.fromhex(ack["frame_hex"])


def test_vector_frames_are_answered_over_pty(make) -> None:
    """Every host_to_card vector sent to a 5-axis card gets exactly one reply, same SEQ."""
    _emu, host = make(n_axes=5)
    for vec in VECTORS["frames"]:
        if vec["direction"] != "host_to_card" or vec["name"] == "move_to_with_sof_in_payload":
            continue
        reply = host.send(bytes.fromhex(vec["frame_hex"]))
        assert reply is not None and reply[0] == vec["seq"], vec["name"]
    _two, host2 = make(n_axes=2)
    vec = next(v for v in VECTORS["frames"] if v["name"] == "move_to_with_sof_in_payload")
    seq, code, body = host2.send(bytes.fromhex(vec["frame_hex"]))
    assert (seq, code, body) == (126, NAK, bytes([MOVE_TO, NOT_CONFIGURED]))


# --------------------------------------------------------------------------- receiver FSM


def _feed_chunks(rx: Receiver, data: bytes, cuts: list[int], gaps: list[float]) -> list:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    out, now = [], 0.0
    for (a, b), gap in zip(itertools.pairwise(points), gaps + [0.0] * len(points), strict=False):
        now += gap
        out += rx.feed(data[a:b], now)
    return out


_byte = st.sampled_from([0x7E, 0x00, 0x01, 0x02, 0xFF]) | st.integers(0, 255)  # SOF-heavy
_noise = st.lists(_byte, max_size=30)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(
    data=st.lists(_byte, max_size=600).map(bytes),
    cuts=st.lists(st.integers(0, 600), max_size=20),
    gaps=st.lists(st.floats(0, 0.02), max_size=20),
)
def test_receiver_never_raises_on_random_input(data: bytes, cuts: list, gaps: list) -> None:
    rx = Receiver()
    frames = _feed_chunks(rx, data, cuts, gaps)
    frames += rx.poll(1e6)
    assert rx.idle
    for f in frames:
        assert crc16(f.raw[1:]) == 0 and len(f.raw) == f.raw[1] + 4


_frames = st.builds(
    frame, st.integers(0, 255), st.integers(0, 255), st.binary(max_size=40)
)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(
    parts=st.lists(st.tuples(_noise.map(bytes), _frames), min_size=1, max_size=6),
    tail=_noise.map(bytes),
    cuts=st.lists(st.integers(0, 2000), max_size=15),
)
def test_receiver_finds_good_frames_among_garbage(parts: list, tail: bytes, cuts: list) -> None:
    stream = b"".join(g + f for g, f in parts) + tail
    rx = Receiver()
    out = _feed_chunks(rx, stream, cuts, [0.001] * len(cuts))  # < 5 ms between bytes
    out += rx.poll(10.0)  # end of stream: partial false starts time out and are re-scanned
    got = [f.raw for f in out]
    it = iter(got)
    assert all(any(g == want for g in it) for _, want in parts), "a good frame was lost"


def test_receiver_rescans_after_crc_error_and_counts() -> None:
    good = frame(3, STATUS)
    bad = bytearray(frame(2, MOVE, move(20000, 1, 2)))
    bad[6] ^= 0x10
    rx = Receiver()
    out = rx.feed(bytes(bad) + good, 0.0)
    assert [f.raw for f in out] == [good] and rx.crc_errors == 1
    # A false SOF with a long LEN right before a good frame: found once the CRC fails.
    rx2 = Receiver()
    out = rx2.feed(b"\x7e\x10" + good + bytes(20), 0.0)
    assert [f.raw for f in out] == [good] and rx2.crc_errors == 1


def test_receiver_inter_byte_timeout_is_a_framing_error() -> None:
    good = frame(9, STATUS)
    rx = Receiver()
    assert rx.feed(good[:4], 0.0) == []
    assert rx.feed(good[4:], 0.0049) != []  # within 5 ms: completes
    assert rx.feed(good[:4], 1.0) == []
    assert rx.feed(good, 1.0061) != []  # the stale partial is dropped, the new frame kept
    assert rx.framing_errors == 1
    assert rx.feed(b"\x7e\x05\x01", 2.0) == [] and rx.poll(2.0051) == []
    assert rx.framing_errors == 2 and rx.idle


def test_receiver_len_below_two_rejected() -> None:
    good = frame(1, STATUS)
    rx = Receiver()
    assert [f.raw for f in rx.feed(b"\x7e\x00\x7e\x01" + good, 0.0)] == [good]
    assert rx.short_len == 2 and rx.crc_errors == 0


# --------------------------------------------------------------------------- section 5


def test_min_rate_truncation(make) -> None:
    _emu, host = ready(make, n_axes=1)  # min_rate 400 -> 8 pulses per 20 ms
    st_ = host.move(20000, 7)
    assert st_["axes"][0]["position"] == 0 and st_["flags"] & F_TRUNC
    assert host.move(20000, -7)["axes"][0]["position"] == 0
    st_ = host.move(20000, 8)  # exactly min_rate: 8e6 < 8e6 is false, so it moves
    assert st_["axes"][0]["position"] == 8 and not st_["flags"] & F_TRUNC
    assert st_["axes"][0]["rate"] == 400
    st_ = host.move(20000, 9)
    assert st_["axes"][0] == dict(position=17, planned=17, encoder=17, rate=450)
    assert st_["card_time_us"] == 4 * 20000 and st_["queue_depth"] == 0


def test_rate_limit_exact(make) -> None:
    _emu, host = ready(make, n_axes=1, max_rate=40000, max_accel=4_000_000_000)
    st_ = host.move(12345, 1000)  # floor(40000 * 12345 / 1e6) = floor(493.8) = 493
    assert st_["axes"][0]["position"] == 493
    assert st_["axes"][0]["rate"] == 39935  # floor(493e6 / 12345)
    assert st_["flags"] & (F_RATE | F_ACCEL | F_TRUNC) == F_RATE
    st_ = host.move(12345, -1000)  # direction change: sign kept, same clamp
    assert st_["axes"][0]["position"] == 0 and st_["axes"][0]["rate"] == -39935
    st_ = host.move(12345, 493)
    assert st_["flags"] & F_RATE == 0 and st_["axes"][0]["position"] == 493


def test_accel_limit_exact(make) -> None:
    _emu, host = ready(make, n_axes=1, max_rate=40000, max_accel=200000, min_rate=400)
    t = 13337  # floor(200000 * 13337 / 1e6) = 2667 steps/s per period
    st_ = host.move(t, 1000)  # rate clamp 533, then r_allow = 400 + 2667 = 3067
    assert st_["axes"][0]["position"] == 40  # floor(3067 * 13337 / 1e6) = floor(40.90)
    assert st_["axes"][0]["rate"] == 2999  # floor(40e6 / 13337)
    assert st_["flags"] & (F_RATE | F_ACCEL) == F_RATE | F_ACCEL
    st_ = host.move(t, 1000)  # r_allow = 2999 + 2667 = 5666 -> floor(75.57) = 75
    assert st_["axes"][0]["position"] == 40 + 75 and st_["axes"][0]["rate"] == 5623
    st_ = host.move(t, 1000)  # r_allow = 5623 + 2667 = 8290 -> floor(110.56) = 110
    assert st_["axes"][0]["position"] == 225
    st_ = host.move(t, 10)  # slowing down is never limited
    assert st_["axes"][0]["position"] == 235 and st_["flags"] & (F_RATE | F_ACCEL | F_TRUNC) == 0
    st_ = host.move(t, -1000)  # direction change: r_prev = 0 again
    assert st_["axes"][0]["position"] == 235 - 40
    host.ack(STOP)  # after a stop r_prev = 0
    assert host.move(t, -1000)["axes"][0]["position"] == 195 - 40


def test_move_to_and_soft_limits(make) -> None:
    _emu, host = ready(make, n_axes=2, limit_min=-100, limit_max=100)
    st_ = decode_status(host.ack(MOVE_TO, move(20000, 80, -30)))
    assert [a["position"] for a in st_["axes"]] == [80, -30] and st_["faults"] == 0
    st_ = host.move(20000, 80, -10)  # axis 0 cut to end on limit_max
    assert [a["position"] for a in st_["axes"]] == [100, -40]
    assert st_["axes"][0]["planned"] == 100
    assert st_["faults"] == LIMIT and st_["fault_axes"] == 0b01
    assert host.nak(MOVE, move(20000, 0, 0)) == FAULTED
    host.ack(CLEAR_FAULT)
    host.ack(ENABLE, struct.pack("<BH", 1, 0))
    st_ = decode_status(host.ack(MOVE_TO, move(20000, 60, -150)))
    assert [a["position"] for a in st_["axes"]] == [60, -100]
    assert st_["fault_axes"] == 0b10


# --------------------------------------------------------------------------- section 3


def test_duplicate_executes_once(make) -> None:
    emu, host = ready(make, n_axes=1)
    raw = frame(40, MOVE, move(20000, 50))
    first = host.send(raw)
    second = host.send(raw)
    assert first == second and first[1] == MOVE | 0x80
    st_ = host.status()
    assert st_["axes"][0]["position"] == 50 and st_["duplicates"] == 1
    assert emu.stats.duplicates == 1
    host.send(frame(40, MOVE, move(20000, 60)))  # same SEQ, new content: executed
    assert host.status()["axes"][0]["position"] == 110


def test_identify_clears_duplicate_memory(make) -> None:
    _emu, host = ready(make, n_axes=1)
    raw = frame(50, MOVE, move(20000, 50))
    host.send(raw)
    assert host.send(frame(50, IDENTIFY))[1] == 0x81
    host.send(raw)  # not a retransmit any more: executed again
    st_ = host.status()
    assert st_["axes"][0]["position"] == 100 and st_["duplicates"] == 0


def test_lost_reply_then_retransmit(make) -> None:
    emu, host = ready(make, n_axes=1)
    emu.faults.drop_next_tx(1)
    raw = frame(60, MOVE, move(20000, 30))
    assert host.send(raw, timeout=0.1) is None
    assert host.send(raw) is not None
    st_ = host.status()
    assert st_["axes"][0]["position"] == 30 and st_["duplicates"] == 1
    assert emu.stats.dropped_tx == 1


def test_lost_request_then_retransmit(make) -> None:
    emu, host = ready(make, n_axes=1)
    emu.faults.drop_next_rx(1)
    raw = frame(65, MOVE, move(20000, 30))
    assert host.send(raw, timeout=0.1) is None
    assert emu.card.axes[0].position == 0
    assert host.send(raw) is not None
    st_ = host.status()
    assert st_["axes"][0]["position"] == 30 and st_["duplicates"] == 0 and st_["crc_errors"] == 0
    assert emu.stats.dropped_rx == 1


def test_corrupted_request_is_not_answered(make) -> None:
    emu, host = ready(make, n_axes=1)
    emu.faults.corrupt_next_rx(1)
    raw = frame(70, MOVE, move(20000, 30))
    assert host.send(raw, timeout=0.1) is None
    st_ = host.status()
    assert st_["axes"][0]["position"] == 0 and st_["crc_errors"] == 1
    assert host.send(raw) is not None  # a resend after a lost request executes
    assert host.status()["axes"][0]["position"] == 30
    stats = emu.stats
    assert stats.corrupted_rx == 1 and stats.crc_errors + stats.framing_errors == 1


def test_corrupted_reply_has_one_bit_flipped(make) -> None:
    emu, host = make(n_axes=1)
    emu.faults.corrupt_next_tx(1)
    host.ser.write(frame(5, CONFIG_AXIS, config(0)))
    host.ser.timeout = 0.2
    got = host.ser.read(64)
    want = frame(5, CONFIG_AXIS | 0x80)
    assert len(got) == len(want)
    assert sum(bin(a ^ b).count("1") for a, b in zip(got, want, strict=True)) == 1
    assert emu.stats.corrupted_tx == 1


@pytest.mark.parametrize("inline", [False, True], ids=["thread", "inline"])
def test_garbage_and_corruption_on_the_line(make, inline: bool) -> None:
    emu, host = make(n_axes=1, inline=inline)
    bad = bytearray(frame(1, STATUS))
    bad[3] ^= 0x01
    host.ser.write(b"\x00\x7e\xff\x13" + bytes(bad))
    seq, code, body = host.send(frame(2, STATUS))
    assert (seq, code) == (2, STATUS | 0x80)
    assert decode_status(body)["crc_errors"] >= 1
    host.ser.write(frame(3, STATUS)[:3])  # an incomplete frame, then silence
    time.sleep(0.03)
    seq, code, body = host.send(frame(4, STATUS))
    assert seq == 4 and emu.stats.framing_errors >= 1


@pytest.mark.parametrize("inline", [False, True], ids=["thread", "inline"])
def test_silent_card(make, inline: bool) -> None:
    emu, host = make(n_axes=1, inline=inline)
    emu.set_silent(True)
    assert host.send(frame(1, IDENTIFY), timeout=0.1) is None
    emu.set_silent(False)
    assert host.send(frame(2, IDENTIFY))[1] == 0x81
    assert emu.stats.ignored_silent == 1


def test_fault_plan_is_seeded() -> None:
    def pattern(seed: int) -> list[bool]:
        plan = FaultPlan(seed=seed, drop_tx=0.3, corrupt_rx=0.2)
        return [plan.on_tx(b"\x7e\x02\x00\x81ab") is None for _ in range(50)] + [
            plan.on_rx(b"\x7e\x02\x00\x01ab") != b"\x7e\x02\x00\x01ab" for _ in range(50)
        ]

    assert pattern(3) == pattern(3) and pattern(3) != pattern(4)
    plan = FaultPlan(seed=3, drop_tx=0.3, corrupt_rx=0.2)
    pattern_ = [plan.on_tx(b"x") is None for _ in range(50)]
    assert plan.dropped_tx == sum(pattern_) > 0
    with pytest.raises(ValueError, match="drop_rx"):
        FaultPlan(drop_rx=1.5)


# --------------------------------------------------------------------------- faults


def test_watchdog_latches_and_clear_fault_recovers(make) -> None:
    _emu, host = ready(make, n_axes=1, watchdog_ms=50)
    host.move(20000, 10)
    time.sleep(0.2)
    st_ = host.status()
    assert st_["faults"] == WATCHDOG and not st_["flags"] & F_ENABLED
    assert host.nak(MOVE, move(20000, 10)) == FAULTED
    assert host.nak(ENABLE, struct.pack("<BH", 1, 50)) == FAULTED
    host.ack(CLEAR_FAULT)
    st_ = host.status()
    assert st_["faults"] == 0 and not st_["flags"] & F_ENABLED
    host.ack(ENABLE, struct.pack("<BH", 1, 50))
    assert host.move(20000, 10)["axes"][0]["position"] == 20
    host.ack(ENABLE, struct.pack("<BH", 0, 0))


def test_watchdog_exact_on_the_pure_card() -> None:
    card = PulseCard(1, epoch=0.0)
    card.handle(0, CONFIG_AXIS, config(0), 0.0)
    card.handle(1, ENABLE, struct.pack("<BH", 1, 100), 1.0)
    card.advance(1.1)
    assert card.faults == 0 and card.enabled
    card.advance(1.1001)
    assert card.faults == WATCHDOG and not card.enabled


def test_stall_latches(make) -> None:
    emu, host = ready(make, n_axes=2, stall_threshold=10)
    emu.stall_axis(1)
    st_ = host.move(20000, 50, 50)
    a0, a1 = st_["axes"]
    assert (a1["position"], a1["encoder"]) == (11, 0)  # the 11th pulse makes the error 11 > 10
    assert (a0["position"], a0["encoder"]) == (10, 10)  # all axes stop at that instant
    assert st_["faults"] == STALL and st_["fault_axes"] == 0b10
    assert not st_["flags"] & F_ENABLED
    assert host.nak(MOVE, move(20000, 0, 0)) == FAULTED
    assert emu.card.axes[1].encoder == 0 and emu.card.axes[1].position == 11


def test_limit_switch(make) -> None:
    emu, host = ready(make, n_axes=2)
    emu.set_limit_switch(0, at_steps=30, direction=+1)
    st_ = host.move(20000, 50, 50)
    assert [(a["position"], a["encoder"]) for a in st_["axes"]] == [(30, 30), (50, 50)]
    assert st_["faults"] == LIMIT and st_["fault_axes"] == 0b01
    assert host.nak(MOVE, move(20000, 0, 0)) == FAULTED
    host.ack(CLEAR_FAULT)
    host.ack(ENABLE, struct.pack("<BH", 1, 0))
    assert host.nak(MOVE, move(20000, 20, 0)) == BAD_VALUE  # towards the closed switch
    st_ = host.move(20000, -20, 0)  # away from it
    assert st_["axes"][0]["position"] == 10 and st_["faults"] == 0
    st_ = host.move(20000, 30, 0)  # closes again at 30
    assert st_["axes"][0]["position"] == 30 and st_["faults"] == LIMIT
    emu.clear_limit_switch(0)
    host.ack(CLEAR_FAULT)
    host.ack(ENABLE, struct.pack("<BH", 1, 0))
    assert host.move(20000, 20, 0)["axes"][0]["position"] == 50


def test_driver_fault_and_estop(make) -> None:
    emu, host = ready(make, n_axes=1)
    emu.driver_fault()
    st_ = host.status()
    assert st_["faults"] == DRIVER and st_["fault_axes"] == 0 and not st_["flags"] & F_ENABLED
    host.ack(CLEAR_FAULT)
    host.ack(ENABLE, struct.pack("<BH", 1, 0))
    host.move(20000, 10)
    assert host.ack(ESTOP) == b""
    st_ = host.status()
    assert st_["faults"] == ESTOP_F and not st_["flags"] & F_ENABLED
    assert host.nak(MOVE, move(20000, 10)) == FAULTED
    assert host.nak(ENABLE, struct.pack("<BH", 1, 0)) == FAULTED
    host.ack(CLEAR_FAULT)
    assert host.status()["faults"] == 0
    assert host.nak(MOVE, move(20000, 10)) == NOT_ENABLED


def test_nak_reasons(make) -> None:
    _emu, host = make(n_axes=2)
    assert host.nak(0x55) == UNKNOWN_COMMAND
    assert host.nak(0x90) == UNKNOWN_COMMAND
    assert host.nak(STATUS, b"\x00") == BAD_LENGTH
    assert host.nak(IDENTIFY, b"\x00") == BAD_LENGTH
    assert host.nak(MOVE, move(20000, 1)) == BAD_LENGTH
    assert host.nak(CONFIG_AXIS, config(0)[:-1]) == BAD_LENGTH
    assert host.nak(CONFIG_AXIS, config(2)) == BAD_AXIS
    assert host.nak(ZERO, b"\x04") == BAD_AXIS
    bad_values = (dict(microsteps=3), dict(microsteps=512), dict(gear_num=0),
                  dict(gear_den=0), dict(max_rate=0), dict(min_rate=50000),
                  dict(limit_min=5, limit_max=4))  # fmt: skip
    for bad in bad_values:
        assert host.nak(CONFIG_AXIS, config(0, **bad)) == BAD_VALUE, bad
    assert host.nak(ENABLE, struct.pack("<BH", 2, 0)) == BAD_VALUE
    assert host.nak(MOVE, move(20000, 1, 1)) == NOT_CONFIGURED
    assert host.nak(ZERO, b"\x01") == NOT_CONFIGURED
    assert host.nak(ENABLE, struct.pack("<BH", 1, 0)) == NOT_CONFIGURED
    host.ack(CONFIG_AXIS, config(0))
    host.ack(CONFIG_AXIS, config(1))
    assert host.status()["flags"] & F_CONFIGURED
    assert host.nak(MOVE, move(20000, 10, 10)) == NOT_ENABLED
    host.ack(ENABLE, struct.pack("<BH", 1, 0))
    assert host.nak(MOVE, move(0, 10, 10)) == BAD_VALUE
    host.ack(ESTOP)
    assert host.nak(MOVE_TO, move(20000, 10, 10)) == FAULTED


def test_zero_sets_counters(make) -> None:
    emu, host = ready(make, n_axes=2)
    host.move(20000, 40, -40)
    host.ack(ZERO, b"\x01")
    a0, a1 = host.status()["axes"]
    assert (a0["position"], a0["planned"], a0["encoder"]) == (0, 0, 0)
    assert (a1["position"], a1["encoder"]) == (-40, -40)
    assert emu.card.axes[0].motor == 40  # the motor itself did not move


# --------------------------------------------------------------------------- real time


def test_realtime_move_is_emitted_over_its_period(make) -> None:
    _emu, host = ready(make, n_axes=1, mode="realtime")
    t0 = time.monotonic()
    st_ = host.move(200_000, 100)
    assert st_["axes"][0]["planned"] == 100 and st_["queue_depth"] == 1
    assert st_["flags"] & F_MOVING and not st_["flags"] & F_LOCKSTEP
    assert st_["axes"][0]["position"] < 100
    deadline = t0 + 3.0
    while time.monotonic() < deadline:
        st_ = host.status()
        if st_["queue_depth"] == 0:
            break
        time.sleep(0.02)
    assert time.monotonic() - t0 >= 0.19  # the last pulse is at 199.5 ms into the segment
    assert st_["queue_depth"] == 0 and not st_["flags"] & F_MOVING
    assert st_["axes"][0] == dict(position=100, planned=100, encoder=100, rate=0)


def test_realtime_queue_full_and_busy(make) -> None:
    _emu, host = ready(make, n_axes=1, mode="realtime")
    host.move(1_000_000, 500)
    assert host.nak(CONFIG_AXIS, config(0)) == BUSY
    assert host.nak(ZERO, b"\x01") == BUSY
    for _ in range(15):
        host.move(1_000_000, 0)
    assert host.status()["queue_depth"] == 16
    assert host.nak(MOVE, move(1_000_000, 0)) == QUEUE_FULL
    st_ = decode_status(host.ack(STOP))
    assert st_["queue_depth"] == 0 and st_["axes"][0]["planned"] == st_["axes"][0]["position"]
    host.ack(CONFIG_AXIS, config(0))


def test_realtime_pulses_evenly_spread_on_the_pure_card() -> None:
    card = PulseCard(1, mode="realtime", epoch=0.0)
    card.handle(0, CONFIG_AXIS, config(0, max_accel=10**9), 0.0)
    card.handle(1, ENABLE, struct.pack("<BH", 1, 0), 0.0)
    card.handle(2, MOVE, move(10_000, 10), 0.0)  # pulse k at 1000 * (k + 0.5) us
    card.handle(3, MOVE, move(10_000, -5), 0.0)  # back to back: pulse k at 10 ms + 2000 (k+.5)
    seen = []
    for t_us in (499, 500, 1499, 1500, 9499, 9500, 10_999, 11_000, 19_000, 20_000):
        card.advance(t_us / 1e6)
        seen.append(card.axes[0].position)
    assert seen == [0, 1, 1, 2, 9, 10, 10, 9, 5, 5]
    assert not card.queue and card.axes[0].rate == 0


# --------------------------------------------------------------------------- wraps, pty


def test_counters_wrap_on_the_pure_card() -> None:
    card = PulseCard(1)
    card.handle(0, CONFIG_AXIS, config(0), 0.0)
    card.handle(1, ENABLE, struct.pack("<BH", 1, 0), 0.0)
    card.handle(2, MOVE, move(0xFFFF_FFFF, 0), 0.0)
    reply = card.handle(3, MOVE, move(2, 0), 0.0)
    assert decode_status(reply.payload)["card_time_us"] == 1
    card.duplicates = 0xFFFF
    card.handle(3, MOVE, move(2, 0), 0.0)
    assert decode_status(card.status().pack())["duplicates"] == 0


@pytest.mark.parametrize("inline", [False, True], ids=["thread", "inline"])
def test_unplug_makes_host_io_fail(make, inline: bool) -> None:
    emu, host = make(n_axes=1, inline=inline)
    assert host.send(frame(0, IDENTIFY)) is not None
    emu.unplug()
    assert emu.wait(1.0)
    t0 = time.monotonic()
    with pytest.raises(serial.SerialException):
        host.ser.read(1)
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(serial.SerialException):
        host.ser.write(b"\x7e")
    emu.stop()  # idempotent after an unplug


def test_pty_port_survives_host_reopen() -> None:
    with PtyPort() as port:
        assert port.read(10, 0.01) == b""
        port.write(b"nobody listens")  # must neither block nor raise
        for _ in range(2):
            with serial.Serial(port.device_path, 1_000_000, timeout=1.0) as ser:
                ser.write(b"ping")
                deadline, got = time.monotonic() + 1.0, b""
                while len(got) < 4 and time.monotonic() < deadline:
                    got += port.read(10, 0.05)
                assert got == b"ping"
                port.write(b"pong")
                assert ser.read(4) == b"pong"
        assert port.read(10, 0.01) == b""  # no EIO while no host is open
    assert port.closed and port.read(1, 0.001) == b""
    port.write(b"x")


def test_bad_mode_raises() -> None:
    with pytest.raises(ValueError, match="lockstep"):
        PulseCardEmulator(mode="fast")
    with pytest.raises(ValueError, match="realtime"):
        PulseCard(mode="")


def _byte_at_a_time(data: bytes) -> tuple[list[bytes], tuple[int, int, int, int]]:
    """The frames and counters of the byte machine alone (one byte per feed: no whole-frame fast path)."""
    rx = Receiver()
    out = [f for b in data for f in rx.feed(bytes([b]), 0.0)] + rx.poll(10.0)
    return [f.raw for f in out], (rx.frames, rx.crc_errors, rx.framing_errors, rx.short_len)


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(
    parts=st.lists(st.tuples(_noise.map(bytes), _frames), min_size=1, max_size=6),
    damage=st.lists(st.tuples(st.integers(0, 2000), st.integers(1, 255)), max_size=3),
    cuts=st.lists(st.integers(0, 2000), max_size=15),
)
def test_whole_frame_fast_path_is_the_byte_machine(parts: list, damage: list, cuts: list) -> None:
    """Frames taken whole (the fast path of `Receiver.feed`) are exactly what feeding the same bytes one at a
    time finds: the same frames, CRC errors, framing errors and short LENs, on good, damaged and noisy input
    cut into chunks anywhere."""
    data = damaged_stream(parts, damage)
    rx, out = Receiver(), []
    for chunk in chunks(data, cuts):
        out += rx.feed(chunk, 0.0)
    out += rx.poll(10.0)
    want, counters = _byte_at_a_time(data)
    assert [f.raw for f in out] == want
    assert (rx.frames, rx.crc_errors, rx.framing_errors, rx.short_len) == counters


def test_pulses_due_is_the_exact_rational_formula() -> None:
    """`_pulses_due` in integers equals the spec's rational formula (pulse k at T (k + 0.5) / count)."""
    import math
    import random
    from fractions import Fraction

    from sim_backends.pulse_card.card import _pulses_due

    def spec(count: int, period_us: int, t_us: Fraction | int, strict: bool) -> int:
        if count <= 0:
            return 0
        x = (Fraction(t_us) * 2 * count - period_us) / (2 * period_us)
        return max(0, min(count, math.ceil(x) if strict else math.floor(x) + 1))

    rng = random.Random(7)
    for _ in range(20000):
        count, period = rng.randint(-3, 4000), rng.randint(1, 200_000)
        t = rng.randint(-5, period + 5) if rng.random() < 0.5 else Fraction(rng.randint(-5, 3 * period),
                                                                                rng.randint(1, 9))
        strict = rng.random() < 0.5
        assert _pulses_due(count, period, t, strict=strict) == spec(count, period, t, strict), (count, period, t)


# --------------------------------------------------------------------------- answered in line


def test_inline_card_answers_in_the_hosts_thread(make) -> None:
    """`start_inline`: no server thread; the reply to a write is on the pty by the time the write returns
    (the card read the request off the pty and answered it inside the host's write)."""
    threads = threading.active_count()
    emu, host = ready(make, n_axes=2, inline=True)
    assert not emu.running and emu.inline and threading.active_count() == threads
    host.ser.write(frame(7, MOVE, move(20_000, 40, -25)))
    host.ser.timeout = 0.05  # bytes already written by the card: only the tty layer's hop is left
    reply = host.read_reply(0.05)
    assert reply is not None and parse_frame(reply)[:2] == (7, MOVE | 0x80)
    assert [a["position"] for a in host.status()["axes"]] == [40, -25]


def test_inline_late_reply_comes_late(make) -> None:
    """An injected late reply is not written inside the host's write: it comes `delay_s` after."""
    _emu, host = make(n_axes=1, inline=True, faults=FaultPlan(delay_tx=1.0, delay_s=0.15))
    t0 = time.monotonic()
    host.ser.write(frame(1, IDENTIFY))
    assert host.read_reply(0.05) is None  # not there within 50 ms
    reply = host.read_reply(1.0)
    assert reply is not None and parse_frame(reply)[1] == IDENTIFY | 0x80
    assert time.monotonic() - t0 >= 0.15


def test_inline_url_without_its_device_is_a_clear_error() -> None:
    emu = PulseCardEmulator(n_axes=1)  # created, never served in line
    try:
        with pytest.raises(serial.SerialException, match="no emulated device answers in line on /dev/"):
            serial.serial_for_url(emu.inline_url, 1_000_000)
    finally:
        emu.stop()
    with pytest.raises(RuntimeError, match="already served by its thread"), PulseCardEmulator(n_axes=1) as running:
        running.start_inline()
    inline = PulseCardEmulator(n_axes=1).start_inline()
    try:
        with pytest.raises(RuntimeError, match="already answered in line"):
            inline.start()
    finally:
        inline.stop()


# --------------------------------------------------------------------------- fast paths are the spec's


def _reference_run_segment(card: PulseCard, seg, elapsed_us: int) -> None:
    """`PulseCard._run_segment` as first written (every axis's pulses due by `_pulses_due`, each moving axis
    asked for its first event, `_emit` per axis): what the whole-segment fast path must do exactly."""
    from fractions import Fraction

    from sim_backends.pulse_card.card import _pulses_due, _sign
    from sim_backends.pulse_card.messages import Fault

    period = seg.period_us
    for _ in range(card.n_axes + 1):
        due = [_pulses_due(abs(c), period, elapsed_us, strict=False) for c in seg.counts]
        first = None
        for i, count in enumerate(seg.counts):
            if seg.done[i] >= due[i]:
                continue
            event = card._first_event(i, _sign(count))
            if event is None:
                continue
            k = seg.done[i] + event[0] - 1
            if k >= due[i]:
                continue
            t_event = Fraction((2 * k + 1) * period, 2 * abs(count))
            if first is None or t_event < first[0]:
                first = (t_event, i, event[1])
        if first is None:
            for i, count in enumerate(seg.counts):
                card._emit(i, _sign(count), due[i] - seg.done[i])
                seg.done[i] = max(seg.done[i], due[i])
            return
        t_event, culprit, fault = first
        for i, count in enumerate(seg.counts):
            target = max(_pulses_due(abs(count), period, t_event, strict=i != culprit), seg.done[i])
            card._emit(i, _sign(count), target - seg.done[i])
            seg.done[i] = target
        if fault == Fault.STALL:
            card._latch(Fault.STALL, culprit)
            card._deenergise()
            return
        card._latch(Fault.LIMIT, culprit)
        card._stop_axis(culprit)


def _card_state(card: PulseCard) -> tuple:
    return ([(a.position, a.planned, a.motor, a.encoder_zero, a.rate, a.last_rate) for a in card.axes],
            card.faults, card.fault_axes, card.enabled,
            [(s.counts, s.rates, s.done) for s in card.queue])


_axis_case = st.tuples(
    st.integers(-300, 300),  # count
    st.sampled_from([0, 0, 3, 20]),  # stall threshold
    st.integers(-30, 30),  # position - encoder
    st.booleans(),  # stalled
    st.one_of(st.none(), st.tuples(st.integers(-200, 200), st.sampled_from([-1, 1]))),  # switch
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(axes=st.lists(_axis_case, min_size=1, max_size=6), period=st.integers(1, 40_000),
       part=st.sampled_from([None, 0, 1, 2, 3]))
def test_whole_segment_fast_path_is_the_general_one(axes: list, period: int, part: int | None) -> None:
    """`_run_segment` on the whole segment (a lockstep MOVE: every pulse due, and no event looked for on an axis
    that cannot have one) leaves the card exactly as the general formula does: counters, motors, faults, the
    queue, with stalls, limit switches and counters that already disagree; a part of a segment too."""
    import copy

    from sim_backends.pulse_card.card import LimitSwitch, Segment
    from sim_backends.pulse_card.messages import AxisConfig as CardAxisConfig

    card = PulseCard(len(axes))
    card.enabled = True
    for i, (_count, threshold, slip, stalled, switch) in enumerate(axes):
        ax = card.axes[i]
        ax.config = CardAxisConfig(i, 0, 200, 16, 1, 1, 40000, 200000, 0, threshold, 0, 0)
        ax.position, ax.motor, ax.stalled = 100 + slip, 100, stalled
        ax.switch = None if switch is None else LimitSwitch(100 + switch[0], switch[1])
    counts = [a[0] for a in axes]
    card.queue.append(Segment(period, counts, [c * 50 for c in counts], 0, [0] * len(axes)))
    reference = copy.deepcopy(card)
    elapsed = period if part is None else period * part // 4
    card._run_segment(card.queue[0], elapsed)
    _reference_run_segment(reference, reference.queue[0], elapsed)
    assert _card_state(card) == _card_state(reference)


def _reference_status_pack(status: Status) -> bytes:
    """`Status.pack` as first written: the head, then each axis's counters wrapped to i32 one by one."""
    from sim_backends.pulse_card.messages import wrap_i32

    head = struct.pack("<IHHBBHH", status.card_time_us & 0xFFFF_FFFF, status.flags, status.faults,
                       status.fault_axes, status.queue_depth, status.crc_errors & 0xFFFF, status.duplicates & 0xFFFF)
    return head + b"".join(struct.pack("<iiii", *(wrap_i32(v) for v in (a.position, a.planned, a.encoder, a.rate)))
                           for a in status.axes)


_counter = st.integers(-(2**40), 2**40)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**40), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF), st.integers(0, 255),
       st.integers(0, 255), st.integers(0, 2**20), st.integers(0, 2**20),
       st.lists(st.tuples(_counter, _counter, _counter, _counter), max_size=8))
def test_status_pack_wraps_like_the_spec(clock: int, flags: int, faults: int, fault_axes: int, depth: int,
                                         crc_errors: int, duplicates: int, axes: list) -> None:
    status = Status(clock, flags, faults, fault_axes, depth, crc_errors, duplicates,
                    tuple(AxisStatus(*a) for a in axes))
    assert status.pack() == _reference_status_pack(status)


def test_status_payload_is_the_status_packed() -> None:
    """The card answers STATUS, MOVE, MOVE_TO and STOP with `_status_payload`: the bytes of `status().pack()`,
    through faults, a wrapped clock and counters past i32."""
    card = PulseCard(3)
    for i in range(3):
        card.handle(i, CONFIG_AXIS, config(i, stall_threshold=5 if i == 1 else 0), 0.0)
    card.handle(3, ENABLE, struct.pack("<BH", 1, 0), 0.0)
    for seq, (cmd, payload) in enumerate([(MOVE, move(20_000, 300, -200, 5)), (STATUS, b""),
                                          (MOVE, move(0xFFFF_FFFF, 0, 0, 0)), (MOVE, move(20_000, 10, 10, 10))],
                                         start=4):
        reply = card.handle(seq, cmd, payload, 0.0)
        assert reply.payload == card.status().pack() == _reference_status_pack(card.status())
    card.axes[0].position = card.axes[0].planned = 2**31 + 5  # a counter past i32 wraps on the wire
    card.stall_axis(1)
    reply = card.handle(9, MOVE, move(20_000, 0, 40, 0), 0.0)  # the stalled axis trips STALL
    assert decode_status(reply.payload)["faults"] & STALL
    assert reply.payload == card.status().pack() == _reference_status_pack(card.status())
    reply = card.handle(10, STOP, b"", 0.0)
    assert reply.payload == card.status().pack() == _reference_status_pack(card.status())


def test_pty_port_write_the_pty_does_not_take_at_once_is_finished(monkeypatch: pytest.MonkeyPatch) -> None:
    """PtyPort.write tries one os.write; what the pty does not take then (a full buffer) goes out after it."""
    import sim_backends.pty_port as pty_port

    real_os = pty_port.os

    class _ShortFirstWrite:
        calls = 0

        def __getattr__(self, name: str) -> object:
            return getattr(real_os, name)

        def write(self, fd: int, data: bytes) -> int:
            _ShortFirstWrite.calls += 1
            if _ShortFirstWrite.calls == 1:
                raise BlockingIOError  # no room at all the first time
            return real_os.write(fd, bytes(data)[:3])  # then three bytes a write

    with PtyPort() as port, serial.Serial(port.device_path, 1_000_000, timeout=1.0) as ser:
        monkeypatch.setattr(pty_port, "os", _ShortFirstWrite())
        port.write(b"0123456789")
        monkeypatch.undo()
        assert ser.read(10) == b"0123456789"
        assert _ShortFirstWrite.calls == 1 + 4


def _reference_process(card: PulseCard, data: bytes, now: float) -> list[bytes]:
    """`PulseCardEmulator._process` of a fault-free lockstep card as first written: the card advanced to `now`
    before the bytes, every frame handled (each `handle` advancing again) and the card advanced to `now` after."""
    if data:
        card.advance(now)
    replies = []
    for good in Receiver().feed(data, now):
        reply = card.handle(good.seq, good.cmd, good.payload, now)
        replies.append(encode_frame(reply.seq, reply.code, reply.payload))
    card.advance(now)
    return replies


def _whole_card_state(card: PulseCard) -> tuple:
    return (_card_state(card), card.clock_us, card.last_rx, card.watchdog_ms, card.duplicates, card.segment_flags)


def test_lockstep_process_advances_the_card_like_around_each_request() -> None:
    """A lockstep card is advanced to a request's arrival once, not again after it: the replies and the card's
    state are those of advancing it before and after every request too (the watchdog running out between them,
    ENABLE with and without one, several frames in one read, idle polls)."""
    import random

    rng = random.Random(5)
    for _case in range(20):
        n_axes = rng.randint(1, 4)
        emu = PulseCardEmulator(n_axes=n_axes, mode="lockstep")
        try:
            ref = PulseCard(n_axes, mode="lockstep", epoch=emu.card.epoch)
            now, seq = 10.0, 0
            for _ in range(60):
                now += rng.choice([0.0, 0.001, 0.02, 0.06, 0.3])
                requests = []
                for _ in range(rng.choice([0, 1, 1, 1, 2])):
                    seq = (seq + 1) & 0xFF
                    kind = rng.random()
                    if kind < 0.15:
                        requests.append(frame(seq, CONFIG_AXIS, config(rng.randrange(n_axes), min_rate=0)))
                    elif kind < 0.3:
                        requests.append(frame(seq, ENABLE, struct.pack("<BH", 1, rng.choice([0, 50, 100]))))
                    elif kind < 0.35:
                        requests.append(frame(seq, CLEAR_FAULT))
                    elif kind < 0.45:
                        requests.append(frame(seq, STATUS))
                    else:
                        requests.append(frame(seq, MOVE, move(20_000, *(rng.randint(-50, 50) for _ in range(n_axes)))))
                data = b"".join(requests)
                assert emu._process(data, now) == _reference_process(ref, data, now)
                assert _whole_card_state(emu.card) == _whole_card_state(ref)
        finally:
            emu.stop()


def test_configured_is_every_axis_configured() -> None:
    """`configured`, kept once it is True, is every axis configured: in STATUS flags and MOVE's NOT_CONFIGURED."""
    import random

    rng = random.Random(2)
    for _case in range(20):
        n_axes = rng.randint(1, 5)
        card = PulseCard(n_axes)
        for seq in range(3 * n_axes):
            card.handle(seq, CONFIG_AXIS, config(rng.randrange(n_axes)), 0.0)
            every = all(ax.config is not None for ax in card.axes)
            assert card.configured == every
            assert bool(decode_status(card.handle(seq, STATUS, b"", 0.0).payload)["flags"] & F_CONFIGURED) == every
            reply = card.handle(seq, MOVE, move(20_000, *[0] * n_axes), 0.0)
            assert (reply.payload == nak_payload(MOVE, NOT_CONFIGURED)) == (not every)


class _ReferencePlan(FaultPlan):
    """`LinkFaults.on_rx` / `on_tx` as first written: every probability asked through `_chance`."""

    def on_rx(self, frame: bytes) -> bytes | None:
        from sim_backends.link_faults import flip_one_bit

        if self.pending_drop_rx > 0 or self._chance(self.drop_rx):
            self.pending_drop_rx = max(0, self.pending_drop_rx - 1)
            self.dropped_rx += 1
            return None
        if self.pending_corrupt_rx > 0 or self._chance(self.corrupt_rx):
            self.pending_corrupt_rx = max(0, self.pending_corrupt_rx - 1)
            self.corrupted_rx += 1
            return flip_one_bit(frame, self.rng)
        return frame

    def on_tx(self, frame: bytes) -> bytes | None:
        from sim_backends.link_faults import flip_one_bit

        if self.pending_drop_tx > 0 or self._chance(self.drop_tx):
            self.pending_drop_tx = max(0, self.pending_drop_tx - 1)
            self.dropped_tx += 1
            return None
        if self.delay_s > 0.0 and self._chance(self.delay_tx):
            self.delayed_tx += 1
            self.delay_due_s += self.delay_s
        damaged = self._damage_tx(frame)
        if damaged is not None:
            return damaged
        if self.pending_corrupt_tx > 0 or self._chance(self.corrupt_tx):
            self.pending_corrupt_tx = max(0, self.pending_corrupt_tx - 1)
            self.corrupted_tx += 1
            return flip_one_bit(frame, self.rng)
        return frame


def test_fault_plan_draws_like_chance_for_every_probability() -> None:
    """on_rx / on_tx test a zero probability in line: the same faults, counters and random draws as asking
    `_chance` for each, with probabilities zero or not, one-shot faults and delays (set live, as tests do)."""
    import dataclasses
    import random

    rng = random.Random(9)
    for seed in range(30):
        fields = {name: rng.choice([0.0, 0.0, 0.2, 1.0]) for name in FaultPlan.PROBABILITIES}
        fields["delay_s"] = rng.choice([0.0, 0.01])
        plan, ref = FaultPlan(seed=seed, **fields), _ReferencePlan(seed=seed, **fields)
        for step in range(200):
            if step % 50 == 25:  # a fault armed or a probability changed while the link runs
                for p in (plan, ref):
                    p.drop_next_tx(1)
                    p.corrupt_next_rx(2)
                    p.drop_rx = 0.0 if step == 75 else 0.3
            data = bytes(rng.randrange(256) for _ in range(rng.randint(1, 12)))
            assert plan.on_rx(data) == ref.on_rx(data)
            assert plan.on_tx(data) == ref.on_tx(data)
            assert plan.take_delay() == ref.take_delay()
        assert plan.rng.getstate() == ref.rng.getstate()
        assert {f.name: getattr(plan, f.name) for f in dataclasses.fields(plan) if f.name != "rng"} == \
               {f.name: getattr(ref, f.name) for f in dataclasses.fields(ref) if f.name != "rng"}


def _reference_limit(card: PulseCard, period_us: int, requested: list[int]) -> tuple[list[int], list[int]]:
    """`PulseCard._limit` as first written: section 5 steps 1-4 per axis from its AXIS_CONFIG."""
    from sim_backends.pulse_card.messages import Fault

    t, flags, counts, rates = period_us, 0, [], []
    for i, (ax, n) in enumerate(zip(card.axes, requested, strict=True)):
        cfg = ax.config
        assert cfg is not None
        s = (n > 0) - (n < 0)
        mag = abs(n)
        if mag * 1_000_000 > cfg.max_rate * t:
            mag = cfg.max_rate * t // 1_000_000
            flags |= F_RATE
        last = ax.last_rate
        r_prev = abs(last) if last == 0 or (last > 0) - (last < 0) == s else 0
        r_allow = max(r_prev, cfg.min_rate) + cfg.max_accel * t // 1_000_000
        if mag * 1_000_000 > r_allow * t:
            mag = r_allow * t // 1_000_000
            flags |= F_ACCEL
        if 0 < mag * 1_000_000 < cfg.min_rate * t:
            mag = 0
            flags |= F_TRUNC
        n = s * mag
        if cfg.soft_limits:
            end = ax.planned + n
            if n > 0 and end > cfg.limit_max:
                n = max(0, cfg.limit_max - ax.planned)
                card._latch(Fault.LIMIT, i)
            elif n < 0 and end < cfg.limit_min:
                n = min(0, cfg.limit_min - ax.planned)
                card._latch(Fault.LIMIT, i)
        rate = n * 1_000_000 // t if n >= 0 else -(-n * 1_000_000 // t)
        ax.last_rate = rate
        counts.append(n)
        rates.append(rate)
    card.segment_flags = flags
    return counts, rates


def test_segment_limits_are_the_first_written_ones() -> None:
    """`_limit` with its per-period axis terms kept (and a zero count taken at once) limits exactly as the spec's
    steps written out per axis: counts, rates, flags, faults, for changing periods, configurations replaced by
    CONFIG_AXIS or written directly, soft limits, start rates, reversals."""
    import copy
    import random

    from sim_backends.pulse_card.messages import AxisConfig as CardAxisConfig

    rng = random.Random(4)
    for _case in range(40):
        n_axes = rng.randint(1, 5)
        card = PulseCard(n_axes)

        def configure(i: int) -> CardAxisConfig:
            limit = rng.choice([0, 0, 300, 5000])
            return CardAxisConfig(i, 0, 200, 16, 1, 1, rng.choice([2000, 40000]), rng.choice([5000, 200000]),
                                  rng.choice([0, 0, 300, 1500]), 0, -limit, limit)

        for i in range(n_axes):
            card.axes[i].config = configure(i)
        period = rng.choice([1000, 20_000, 33_333])
        for _step in range(80):
            if rng.random() < 0.1:
                period = rng.choice([1000, 20_000, 33_333, 50_000])
            if rng.random() < 0.05:
                card.axes[rng.randrange(n_axes)].config = configure(0)  # replaced: its terms are new too
            requested = [rng.choice([0, 0, rng.randint(-3000, 3000), rng.randint(-30, 30)]) for _ in range(n_axes)]
            reference = copy.deepcopy(card)
            want = _reference_limit(reference, period, requested)
            assert card._limit(period, requested) == want
            assert _whole_card_state(card) == _whole_card_state(reference)
            for ax, n in zip(card.axes, want[0], strict=True):  # the segment queued: where the axes' queues end
                ax.planned += n
            for ax, n in zip(reference.axes, want[0], strict=True):
                ax.planned += n
