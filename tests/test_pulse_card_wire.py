"""Host-side codec of the pulse-card protocol against the published vectors."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.pulse_card.wire import (
    AxisConfig,
    Frame,
    FrameParser,
    Identity,
    Status,
    crc16,
    encode_enable,
    encode_frame,
    encode_move,
    encode_zero,
)
from tests.damaged_streams import chunks, damaged_stream

VECTORS = json.loads((Path(__file__).parents[1] / "docs" / "pulse_card_vectors.json").read_text())
FRAMES = {v["name"]: v for v in VECTORS["frames"]}


@pytest.mark.parametrize("vector", VECTORS["crc"]["vectors"], ids=lambda v: v["input_hex"] or "empty")
def test_crc_vectors(vector: dict) -> None:
    assert crc16(bytes.fromhex(vector["input_hex"])) == int(vector["crc"], 16)


def test_crc_residue_over_whole_frame_is_zero() -> None:
    frame = bytes.fromhex(FRAMES["move"]["frame_hex"])
    assert crc16(frame[1:]) == 0


@pytest.mark.parametrize("vector", VECTORS["frames"], ids=lambda v: v["name"])
def test_every_vector_encodes_and_parses(vector: dict) -> None:
    payload = bytes.fromhex(vector["payload_hex"])
    frame = encode_frame(vector["seq"], vector["cmd"], payload)
    assert frame.hex() == vector["frame_hex"]
    assert FrameParser().feed(frame) == [Frame(vector["seq"], vector["cmd"], payload)]


def test_payload_encoders_match_vectors() -> None:
    f = FRAMES["config_axis"]["fields"]
    cfg = AxisConfig(axis=f["axis"], invert_dir=bool(f["flags"] & 1), **{
        k: f[k] for k in ("steps_per_rev", "microsteps", "gear_num", "gear_den", "max_rate", "max_accel",
                          "min_rate", "stall_threshold", "limit_min", "limit_max")})
    assert cfg.encode().hex() == FRAMES["config_axis"]["payload_hex"]
    e = FRAMES["enable"]["fields"]
    assert encode_enable(bool(e["enable"]), e["watchdog_ms"]).hex() == FRAMES["enable"]["payload_hex"]
    m = FRAMES["move"]["fields"]
    assert encode_move(m["period_us"], m["counts"]).hex() == FRAMES["move"]["payload_hex"]
    assert encode_zero(FRAMES["zero"]["fields"]["axis_mask"]).hex() == FRAMES["zero"]["payload_hex"]


def test_reply_decoders_match_vectors() -> None:
    ident = Identity.decode(bytes.fromhex(FRAMES["identify_ack"]["payload_hex"]))
    f = FRAMES["identify_ack"]["fields"]
    assert (ident.n_axes, ident.queue_capacity, ident.serial_number, ident.model) == (
        f["n_axes"], f["queue_capacity"], f["serial_number"], f["model"])
    assert ident.lockstep is True
    status = Status.decode(bytes.fromhex(FRAMES["status_ack"]["payload_hex"]))
    f = FRAMES["status_ack"]["fields"]
    assert status.card_time_us == f["card_time_us"] and status.crc_errors == f["crc_errors"]
    assert [a.__dict__ for a in status.axes] == f["axes"]


def test_malformed_payloads_raise_value_error() -> None:
    with pytest.raises(ValueError, match="IDENTITY payload is 3 bytes"):
        Identity.decode(b"abc")
    with pytest.raises(ValueError, match="not 14 \\+ 16 x n_axes"):
        Status.decode(bytes(20))


def test_encode_frame_rejects_out_of_range() -> None:
    with pytest.raises(ValueError):
        encode_frame(256, 1)
    with pytest.raises(ValueError):
        encode_frame(0, 1, bytes(254))


def test_good_frame_after_corrupted_one_is_found() -> None:
    good = bytes.fromhex(FRAMES["status_ack"]["frame_hex"])
    bad = bytearray(good)
    bad[10] ^= 0x40
    parser = FrameParser()
    frames = parser.feed(bytes(bad) + good)
    assert frames == [Frame(9, 0x90, bytes.fromhex(FRAMES["status_ack"]["payload_hex"]))]
    assert parser.crc_errors == 1


def test_sof_inside_payload_and_bytewise_feeding() -> None:
    frame = bytes.fromhex(FRAMES["move_to_with_sof_in_payload"]["frame_hex"])
    parser = FrameParser()
    out = []
    for b in b"\x7e\x00garbage" + frame:
        out += parser.feed(bytes([b]))
    assert [f.seq for f in out] == [0x7E]
    assert struct.unpack("<I2i", out[0].payload)[2] == 0x7E7E


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=80), max_size=20))
def test_random_bytes_never_raise_and_terminate(chunks: list[bytes]) -> None:
    parser = FrameParser()
    for chunk in chunks:
        for frame in parser.feed(chunk):
            assert encode_frame(frame.seq, frame.cmd, frame.payload)  # only whole, valid frames come out


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 255), st.binary(max_size=60), st.integers(1, 40))
def test_valid_frame_survives_garbage_prefix(garbage: bytes, seq: int, payload: bytes, split: int) -> None:
    frame = encode_frame(seq, 0x90, payload)
    data = garbage + frame + frame
    parser = FrameParser()
    out = []
    for i in range(0, len(data), split):
        out += parser.feed(data[i : i + split])
    # A partial false frame in the garbage may swallow bytes, but the CRC rejects it and the
    # parser re-scans, so both real frames still come out, last.
    assert out[-2:] == [Frame(seq, 0x90, payload)] * 2


# --- the fast paths are the general ones --------------------------------------------------------------

_frames = st.builds(lambda seq, cmd, payload: encode_frame(seq, cmd, payload),
                    st.integers(0, 255), st.integers(0, 255), st.binary(max_size=40))
_noise = st.binary(max_size=12)


@settings(max_examples=300, deadline=None)
@given(parts=st.lists(st.tuples(_noise, _frames), min_size=1, max_size=6),
       damage=st.lists(st.tuples(st.integers(0, 2000), st.integers(1, 255)), max_size=3),
       cuts=st.lists(st.integers(0, 2000), max_size=12))
def test_whole_frame_fast_path_is_the_parsing_loop(parts: list, damage: list, cuts: list) -> None:
    """`FrameParser.feed` takes a whole frame with nothing buffered at once (a reply read in one piece); it finds
    exactly what one byte per feed (never that path) finds: the same frames, CRC errors and discarded bytes, on
    good, damaged and noisy input cut into chunks anywhere (a single whole chunk included)."""
    data = damaged_stream(parts, damage)
    chunked, out = FrameParser(), []
    for chunk in chunks(data, cuts):
        out += chunked.feed(chunk)
    bytewise = FrameParser()
    want = [f for b in data for f in bytewise.feed(bytes([b]))]
    chunked.reset()
    bytewise.reset()
    assert out == want
    assert (chunked.crc_errors, chunked.discarded_bytes) == (bytewise.crc_errors, bytewise.discarded_bytes)
    whole = FrameParser()
    assert whole.feed(data) == want and whole.crc_errors == bytewise.crc_errors


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 0xFFFF_FFFF), st.lists(st.integers(-(2**31), 2**31 - 1), max_size=8))
def test_encode_move_is_the_period_then_the_counts(period_us: int, counts: list[int]) -> None:
    assert encode_move(period_us, counts) == struct.pack("<I", period_us) + struct.pack(f"<{len(counts)}i", *counts)


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=14, max_size=14), st.lists(st.binary(min_size=16, max_size=16), max_size=8))
def test_status_decode_is_the_head_then_each_axis(head: bytes, axes: list[bytes]) -> None:
    status = Status.decode(head + b"".join(axes))
    assert (status.card_time_us, status.flags, status.faults, status.fault_axes, status.queue_depth,
            status.crc_errors, status.duplicates) == struct.unpack("<IHHBBHH", head)
    assert [tuple(a.__dict__.values()) for a in status.axes] == [struct.unpack("<iiii", a) for a in axes]


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=14, max_size=14), st.lists(st.binary(min_size=16, max_size=16), max_size=8))
def test_status_decode_builds_what_the_constructors_build(head: bytes, axes: list[bytes]) -> None:
    """`Status.decode` fills its objects' fields in (as pickle does): equal, same repr, hash and fields in the
    same order as `Status(...)` of `AxisStatus(...)`, and as frozen."""
    import dataclasses

    from drivers.pulse_card.wire import AxisStatus, move_layout

    got = Status.decode(head + b"".join(axes))
    want = Status(*struct.unpack("<IHHBBHH", head), axes=tuple(AxisStatus(*struct.unpack("<iiii", a)) for a in axes))
    assert got == want and repr(got) == repr(want) and hash(got) == hash(want)
    assert list(vars(got).items()) == list(vars(want).items())
    assert [list(vars(a).items()) for a in got.axes] == [list(vars(a).items()) for a in want.axes]
    assert type(got) is Status and all(type(a) is AxisStatus for a in got.axes)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.flags = 0  # type: ignore[misc]
    counts = list(struct.unpack(f"<{len(axes)}i", b"".join(a[:4] for a in axes)))
    assert move_layout(len(counts)).pack(7, *counts) == encode_move(7, counts)
