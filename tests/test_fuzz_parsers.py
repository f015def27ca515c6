"""Fuzzing every parser that reads outside bytes: a seeded sample of each (benchmarks/fuzzing/), and hypothesis.

`hil bench fuzz_parsers` runs 100,000 inputs into each parser; here a few thousand at most, seeded, so the
suite stays fast and deterministic. Each sample must give no crash (an exception that is not the parser's
documented error, or garbage taken as valid) and no hang, and must both accept and reject inputs (a sample
that only ever hits one path tests little). Where a parser takes any bytes, hypothesis adds its own inputs
(derandomized, tests/conftest.py). The Dynamixel parser and driver have their samples in
test_dynamixel_packet.py and test_dynamixel_driver_fuzz.py; what fuzzing found is in test_fuzz_findings.py.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks import fuzz_parsers
from benchmarks.fuzzing import (
    can_driver,
    can_drives,
    config_loaders,
    mcap_reader,
    model_file,
    pulse_card_driver,
    pulse_card_emulator,
    socketcand,
)
from benchmarks.fuzzing.bring_up import ATTEMPTS, brought_up
from benchmarks.fuzzing.can_drives import Drives
from benchmarks.fuzzing.protocol_fuzz import register, unregister
from benchmarks.fuzzing.recording_sample import sample_recording
from benchmarks.fuzzing.socketcand import ParserClient
from benchmarks.fuzzing.tally import HANG_S, GarbageAccepted, Tally
from control.learning import ModelFileError, load_model
from drivers import DeviceTimeout
from hil.run.config import load_bench, load_scenario
from hil.run.config_files import BenchConfigError
from recordings import RecordingError, read_recording
from sim_backends.pulse_card.card import PulseCard
from sim_backends.pulse_card.receiver import Receiver

SAMPLES: dict[str, tuple[Callable[[int, int], Tally], int]] = {
    "pulse_card_emulator": (pulse_card_emulator.fuzz, 5000),
    "pulse_card_driver": (pulse_card_driver.fuzz, 3000),
    "can_drives": (can_drives.fuzz, 5000),
    "can_driver": (can_driver.fuzz, 4000),
    "socketcand_server": (socketcand.fuzz, 5000),
    "mcap_reader": (mcap_reader.fuzz, 800),
    "bench_loader": (config_loaders.fuzz_bench, 800),
    "scenario_loader": (config_loaders.fuzz_scenario, 600),
    "model_file": (model_file.fuzz, 2000),
}
"""Parser -> (its fuzz target, inputs in the sample here)."""

_ANY_BYTES = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("name", list(SAMPLES))
def test_seeded_sample_neither_crashes_nor_hangs(name: str) -> None:
    target, count = SAMPLES[name]
    tally = target(count, 20261214)
    assert tally.inputs == count
    assert tally.crashes == 0 and tally.hangs == 0, str(tally)
    assert tally.accepted > 0 and tally.rejected > 0, str(tally)
    assert tally.max_s < HANG_S


def test_the_benchmark_reports_every_figure_of_each_parser_in_two_processes() -> None:
    names = ["socketcand_server", "pulse_card_emulator", "dynamixel_emulator"]
    figures = fuzz_parsers.run(50, seed=3, names=names, workers=2)
    for name in names:
        assert figures[f"{name}.inputs"] == 50
        assert figures[f"{name}.crashes"] == 0 and figures[f"{name}.hangs"] == 0
        assert figures[f"{name}.rejected"] + figures[f"{name}.accepted"] == 50
    assert figures["total.inputs"] == 150 and figures["dynamixel_stream.lost"] == 0
    assert set(fuzz_parsers.TARGETS) == {*SAMPLES, "dynamixel_emulator", "dynamixel_receive", "dynamixel_driver"}
    with pytest.raises(ValueError, match="unknown parser"):
        fuzz_parsers.run(1, names=["no_such_parser"])


def test_an_oracle_that_fires_is_a_crash_and_a_documented_error_a_rejection() -> None:
    tally = Tally("probe")

    def garbage() -> bool:
        raise GarbageAccepted("taken")

    def refused() -> bool:
        raise KeyError("refused")

    tally.feed(garbage, (KeyError,), b"\x01")
    tally.feed(refused, (KeyError,), b"\x02")
    tally.feed(lambda: True, (KeyError,), b"\x03")
    tally.feed(lambda: 1 / 0 > 0, (KeyError,), b"\x04")
    assert (tally.inputs, tally.crashes, tally.rejected, tally.accepted) == (4, 2, 1, 1)
    assert tally.reasons == {"KeyError": 1} and "GarbageAccepted: taken <- 01" in tally.examples[0]


def test_a_bring_up_that_times_out_is_tried_again() -> None:
    tries: list[int] = []

    @contextlib.contextmanager
    def flaky(fails: int) -> Iterator[int]:
        tries.append(1)
        if len(tries) <= fails:
            raise DeviceTimeout("emulated", "no TPDO within 50 ms")
        yield len(tries)

    with brought_up(lambda: flaky(2)) as value:
        assert value == 3
    tries.clear()
    with pytest.raises(DeviceTimeout), brought_up(lambda: flaky(ATTEMPTS)):
        pass
    assert len(tries) == ATTEMPTS


def test_register_serves_a_fuzz_device() -> None:
    """The `fuzz://` URL handler the pulse-card fuzzer runs the driver on."""
    register("finding-echo", lambda data: data[::-1])
    try:
        port = serial.serial_for_url("fuzz://finding-echo", timeout=0)
        port.write(b"abc")
        assert port.in_waiting == 3 and port.read(10) == b"cba" and port.read(1) == b""
        port.close()
        with pytest.raises(serial.SerialException):
            serial.serial_for_url("fuzz://nothing-here")
    finally:
        unregister("finding-echo")


# --- hypothesis: any bytes --------------------------------------------------------------------------------------


@_ANY_BYTES
@given(st.lists(st.binary(max_size=120), max_size=8), st.floats(0.0, 0.02))
def test_pulse_card_receiver_and_card_take_any_bytes(chunks: list[bytes], gap: float) -> None:
    receiver, card, now = Receiver(), PulseCard(6), 0.0
    for chunk in chunks:
        now += gap
        for frame in receiver.feed(chunk, now) + receiver.poll(now + 1.0):
            assert frame.raw in b"".join(chunks)
            card.handle(frame.seq, frame.cmd, frame.payload, now)


@pytest.fixture(scope="module")
def socketcand_client() -> Iterator[ParserClient]:
    with ParserClient() as client:
        yield client


@_ANY_BYTES
@given(st.binary(max_size=300) | st.text(alphabet="<> sendrtopbcmflu0123456789ABCDEF", max_size=200).map(str.encode))
def test_socketcand_parser_takes_any_bytes(socketcand_client: ParserClient, data: bytes) -> None:
    socketcand_client.feed(b"< open fuzz >< rawmode >" + data)


@pytest.fixture(scope="module")
def drives() -> Iterator[Drives]:
    with Drives() as d:
        yield d


_frames = st.builds(lambda cob, data, ext, remote, error: can.Message(
    arbitration_id=cob, data=b"" if remote else data, is_extended_id=ext, is_remote_frame=remote and not error,
    is_error_frame=error, dlc=len(data)), st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans(),
    st.booleans(), st.booleans())


@_ANY_BYTES
@given(st.lists(_frames, max_size=20))
def test_can_drives_take_any_frames(drives: Drives, frames: list[can.Message]) -> None:
    for msg in frames:
        drives.handle(msg)


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(tmp)


@_ANY_BYTES
@given(st.binary(max_size=600))
def test_recording_reader_and_salvage_take_any_bytes(scratch: Path, data: bytes) -> None:
    path = scratch / "any.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + data if data[:1] == b"\x00" else data)
    for recover in (False, True):
        with contextlib.suppress(RecordingError):
            read_recording(path, recover=recover)


@pytest.fixture(scope="module")
def sample_bytes(scratch: Path) -> bytes:
    return sample_recording(scratch / "sample.mcap").read_bytes()


@_ANY_BYTES
@given(st.integers(0, 20_000), st.binary(min_size=1, max_size=8))
def test_recording_reader_takes_a_sample_with_any_bytes_overwritten(scratch: Path, sample_bytes: bytes, at: int,
                                                                    blob: bytes) -> None:
    at %= len(sample_bytes)
    path = scratch / "overwritten.mcap"
    path.write_bytes(sample_bytes[:at] + blob + sample_bytes[at + len(blob):])
    try:
        read_recording(path)
    except RecordingError:
        if at < 8:  # the magic: not an MCAP file, which salvage refuses too
            return
        read_recording(path, recover=True)  # anything else damaged: salvaged, never refused


@_ANY_BYTES
@given(st.binary(max_size=400) | st.text(max_size=300).map(str.encode))
def test_bench_and_scenario_loaders_take_any_bytes(scratch: Path, data: bytes) -> None:
    path = scratch / "any.toml"
    path.write_bytes(data)
    for load in (load_bench, load_scenario):
        with contextlib.suppress(BenchConfigError):
            load(path)


@_ANY_BYTES
@given(st.binary(max_size=400))
def test_model_loader_takes_any_bytes(scratch: Path, data: bytes) -> None:
    path = scratch / "any.npz"
    path.write_bytes(b"PK\x03\x04" + data if data[:1] == b"\x00" else data)
    with pytest.raises(ModelFileError):
        load_model(path)
