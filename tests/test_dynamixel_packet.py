"""Protocol 2.0 framing of the emulated Dynamixel bus, and its motion planner, in-process.

Packets are built with struct + anycrc (benchmarks/fuzzing/dynamixel_packets.py, an encoder
independent of the emulator's), and checked against the e-manual's worked examples. The fuzz tests
feed a seeded sample of random and mutated packets to the parser (100,000 run in `hil bench
fuzz_parsers`) and require every intact packet back, in order, and every kind of rejection counted.
"""

from __future__ import annotations

import itertools
import math
import random
import struct

import pytest

from benchmarks.fuzzing.dynamixel_packets import CRC, fuzz, packet, stream
from sim_backends.dynamixel.motion import (
    ACCELERATION_UNIT,
    PROFILE_RECTANGULAR,
    PROFILE_TRAPEZOIDAL,
    PROFILE_TRIANGULAR,
    VELOCITY_UNIT,
    plan_move,
    plan_timed,
    plan_velocity,
)
from sim_backends.dynamixel.packet import CrcFailure, Packet, PacketParser, crc16, encode_status, stuff, unstuff


def test_crc_is_buypass_and_matches_the_emanual_ping() -> None:
    assert crc16(b"123456789") == 0xFEE8
    ping = bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    assert crc16(ping[:-2]) == 0x4E19
    assert packet(1, 0x01) == ping
    # The e-manual's status packet of ID 1 (XM430-W210, Model Number 1030, firmware 38).
    assert encode_status(1, 0, bytes((0x06, 0x04, 0x26))) == bytes.fromhex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")


def test_status_packets_are_stuffed_and_length_counts_the_stuffing() -> None:
    data = bytes.fromhex("FF FF FD FF")
    wire = encode_status(3, 0, data)
    assert wire[7:-2] == bytes.fromhex("55 00 FF FF FD FD FF")
    assert struct.unpack_from("<H", wire, 5)[0] == len(wire) - 7
    assert struct.unpack_from("<H", wire, len(wire) - 2)[0] == CRC.calc(wire[:-2])
    assert unstuff(stuff(b"\xff\xff\xfd\xfd\xff\xff\xfd")) == b"\xff\xff\xfd\xfd\xff\xff\xfd"
    assert stuff(b"\xff\xff\xff\xfd") == b"\xff\xff\xff\xfd\xfd"


def test_parser_takes_unstuffed_and_stuffed_packets_alike() -> None:
    params = bytes.fromhex("74 00 FF FF FD FF")  # a WRITE whose data holds FF FF FD
    rx = PacketParser()
    found = rx.feed(packet(1, 0x03, params) + packet(1, 0x03, params, stuffing=True))
    assert [(p.id, p.instruction, p.params) for p in found] == [(1, 3, params)] * 2
    assert rx.packets == 2 and rx.crc_errors == 0


def test_parser_resynchronises_and_counts_each_rejection() -> None:
    good = packet(5, 0x02, bytes.fromhex("84 00 04 00"))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x40
    short_len = b"\xff\xff\xfd\x00\x05\x02\x00\x01\x00"  # LEN 2 < 3
    long_len = b"\xff\xff\xfd\x00\x05\xff\xff"  # LEN 65535
    bad_reserved = b"\xff\xff\xfd\x07"
    rx = PacketParser()
    stream = b"\x00\x13garbage" + bytes(bad_crc) + short_len + long_len + bad_reserved + good
    found = []
    for i in range(len(stream)):  # one byte at a time: the worst case for framing
        found += rx.feed(stream[i : i + 1], 0.0)
    assert [type(f) for f in found] == [CrcFailure, Packet]
    assert found[0].id == 5 and found[1].raw == good
    assert (rx.crc_errors, rx.bad_length, rx.bad_header, rx.packets) == (1, 2, 1, 1)
    assert rx.garbage_bytes > 0 and rx.pending == 0


def test_a_partial_packet_times_out_and_frees_what_it_swallowed() -> None:
    good = packet(2, 0x01)
    lie = b"\xff\xff\xfd\x00\x02\x40\x00"  # claims 64 more bytes, swallows the good packet
    rx = PacketParser()
    assert rx.feed(lie + good, now=1.0) == []
    assert rx.poll(1.001) == []  # within the 1.5 ms inter-byte limit: still waiting
    found = rx.poll(1.01)
    assert [f.raw for f in found] == [good]
    assert rx.timeouts == 1 and rx.pending == 0


FUZZ_PACKETS = 5_000
"""Packets of the seeded burst stream here; `hil bench fuzz_parsers` runs 100,000 (benchmarks/fuzzing)."""


def test_fuzz_random_and_mutated_packets_in_bursts() -> None:
    result = stream(FUZZ_PACKETS)
    # A parser that failed to resynchronise after a rejection would lose hundreds here.
    assert result.recovered >= 0.999 * result.expected, f"{result.lost} of {result.expected} packets lost"
    assert result.forged <= 0.001 * result.expected, f"{result.forged} forged packets"
    rx = result.parser
    assert rx.packets == result.packets
    assert min(rx.crc_errors, rx.bad_length, rx.bad_header, rx.timeouts, rx.garbage_bytes) > 0
    assert result.seconds < 1.0, f"parser too slow: {result.seconds:.2f} s"


def test_fuzz_each_input_alone_through_the_dispatcher() -> None:
    tally = fuzz(3_000, seed=14)
    assert tally.crashes == 0 and tally.hangs == 0, tally
    assert tally.accepted > 500 and tally.rejected > 1000, tally


# --------------------------------------------------------------------------- motion planner


def _sample(traj, t0: float, t1: float, n: int = 400):
    return [(t, *traj.at(t)) for t in (t0 + (t1 - t0) * k / n for k in range(n + 1))]


def test_trapezoid_triangle_and_rectangle_reach_the_goal_within_limits() -> None:
    vmax, amax = 50 * VELOCITY_UNIT, 20 * ACCELERATION_UNIT
    trap = plan_move(0.0, 2048.0, 0.0, 3048.0, vmax, amax)
    assert trap.profile_type == PROFILE_TRAPEZOIDAL
    assert trap.end_time == pytest.approx(1000.0 / vmax + vmax / amax)
    assert trap.at(trap.end_time + 1.0)[:2] == (3048.0, 0.0)
    tri = plan_move(0.0, 0.0, 0.0, 50.0, vmax, amax)
    assert tri.profile_type == PROFILE_TRIANGULAR
    assert tri.end_time == pytest.approx(2 * math.sqrt(50.0 / amax))
    rect = plan_move(0.0, 0.0, 0.0, -500.0, vmax, None)
    assert rect.profile_type == PROFILE_RECTANGULAR
    assert rect.at(0.1)[1] == -vmax and rect.end_time == pytest.approx(500.0 / vmax)


def test_random_moves_respect_velocity_and_acceleration_and_land_exactly() -> None:
    rng = random.Random(7)
    for _ in range(300):
        vmax = rng.uniform(10, 4000)
        amax = rng.uniform(100, 50_000)
        v0 = rng.uniform(-1.5, 1.5) * vmax  # velocity override, possibly too fast or the wrong way
        p0, goal = rng.uniform(-5000, 5000), rng.uniform(-5000, 5000)
        traj = plan_move(0.0, p0, v0, goal, vmax, amax)
        samples = _sample(traj, 0.0, traj.end_time + 0.1)
        for _, _, v, a in samples:
            assert abs(a) <= amax * (1 + 1e-9)
            assert abs(v) <= max(vmax, abs(v0)) * (1 + 1e-9)
        for (t, p, v, _), (t2, p2, _, _) in itertools.pairwise(samples):
            assert abs(p2 - p) <= (abs(v) + amax * (t2 - t)) * (t2 - t) + 1e-6  # continuous
        assert traj.at(traj.end_time + 0.1)[:2] == (goal, 0.0)
        assert traj.at(0.0)[:2] == pytest.approx((p0, v0))


def test_time_based_and_velocity_profiles() -> None:
    timed = plan_timed(0.0, 0.0, 1000.0, t_acc=0.2, t_total=1.0, vmax=10_000.0)
    assert timed.end_time == pytest.approx(1.0)
    assert timed.at(0.5)[1] == pytest.approx(1000.0 / 0.8)
    stretched = plan_timed(0.0, 0.0, 1000.0, t_acc=0.1, t_total=0.2, vmax=500.0)
    assert max(abs(v) for _, _, v, _ in _sample(stretched, 0.0, stretched.end_time)) <= 500.0 + 1e-9
    ramp = plan_velocity(0.0, 100.0, 0.0, 300.0, amax=600.0)
    assert ramp.at(0.25)[1] == pytest.approx(150.0)
    assert ramp.at(2.0)[:2] == pytest.approx((100.0 + 0.5 * 300 * 0.5 + 300 * 1.5, 300.0))
