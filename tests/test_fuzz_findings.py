"""What fuzzing the parsers found (benchmarks/fuzzing/), one regression test each, with the input that showed it.

Each test feeds the parser the kind of input the fuzzer found and requires the documented outcome: a
clean rejection with the parser's own error, garbage not taken as valid, a valid input not lost.
"""

from __future__ import annotations

import copy
import io
import json
import random
import socket
import struct
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from benchmarks.fuzzing import model_file as model_fuzz
from benchmarks.fuzzing.can_driver import deliver
from benchmarks.fuzzing.dynamixel_replies import IDS, loop_bus, status
from benchmarks.fuzzing.mcap_reader import record_offsets
from benchmarks.fuzzing.protocol_fuzz import unregister
from benchmarks.fuzzing.pulse_card_driver import FuzzedCard, fuzzed_driver
from benchmarks.fuzzing.recording_sample import sample_recording
from control.learning import ModelFileError, load_model
from drivers import DeviceTimeout, Lifecycle
from drivers.can_arm import CanArmDriver
from drivers.dynamixel.bus import BlockRead
from drivers.dynamixel.driver import STATE_LENGTH, STATE_START
from drivers.dynamixel.port import Protocol2Handler
from hil.emulated.arm import default_driver_entry, emulated_arm
from hil.run.config import ConfigFileError, load_bench, load_scenario
from hil.run.config_files import BenchConfigError, builtin_config
from recordings import RecordingError, read_recording
from sim_backends.dynamixel.dispatch import Dispatcher
from sim_backends.dynamixel.packet import PacketParser, encode_packet
from sim_backends.dynamixel.servo import Servo
from sim_backends.socketcand_server import SocketcandServer

# --- pulse-card driver -----------------------------------------------------------------------------------------


def test_pulse_card_a_reply_whose_len_lies_does_not_blind_the_next_requests() -> None:
    """Without resends, a reply cut after SOF LEN=255 held every later reply inside that partial frame (259
    bytes: about two STATUS replies): the parser is now dropped when a reply times out."""
    card = FuzzedCard(random.Random(1))
    driver = fuzzed_driver(card, "finding-len-lie")  # retries = 0, reply deadline 1 ms
    try:
        card.mutate = 1.0
        card._damage = lambda wire: b"\x7e\xff"  # type: ignore[method-assign]
        with pytest.raises(DeviceTimeout):
            driver.read()
        card.mutate = 0.0
        driver.recover()  # CLEAR_FAULT and STATUS: answered at once
        driver.enable()
        assert driver.read().faults == ()
    finally:
        driver.close()
        unregister("finding-len-lie")


# --- Dynamixel ---------------------------------------------------------------------------------------------------


def test_dynamixel_a_fast_sync_read_too_long_for_its_len_gets_no_reply() -> None:
    """Fast Sync Read from the broadcast ID of 32,653 bytes from 27 IDs (one of them on the bus): the reply's LEN
    would be 881,740, which does not fit its 16 bits (OverflowError in the emulator's thread)."""
    params = struct.pack("<HH", 0x81BA, 0x7F8D) + bytes((0x22, 0xC5, 0x99, 0x01)) + bytes(range(100, 123))
    found = PacketParser().feed(encode_packet(0xFE, 0x8A, params))
    assert Dispatcher().handle(found[0], [Servo(i) for i in IDS], 0.0).replies == []


def test_dynamixel_status_with_stuffing_then_ff_fd_fd_keeps_its_data() -> None:
    """dynamixel-sdk's removeStuffing dropped a data byte of a status packet whose data holds FF FF FD (stuffed)
    and later FF FD FD: the servo's Sync Read reply was then counted corrupt."""
    data = bytes.fromhex("00fdfd00fdfffffdfdfdff00fffdfd00")
    assert len(data) == STATE_LENGTH
    wire = status(2, 0, data)
    plain = Protocol2Handler().removeStuffing(list(wire))
    assert bytes(plain[9:9 + STATE_LENGTH]) == data and (plain[5] | plain[6] << 8) == STATE_LENGTH + 4
    bus = loop_bus()
    try:
        group = BlockRead(bus.port, bus.ph, STATE_START, STATE_LENGTH, (2,))
        bus.port.margin_ms = 20.0
        bus.port.ser.write(wire)
        bus.port.setPacketTimeout(11 + STATE_LENGTH)
        bus.receive(group)
        assert group.received == [True] and group.data[0] == data
    finally:
        bus.close()


# --- CAN arm driver ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def can_arm() -> Iterator[CanArmDriver]:
    with emulated_arm(default_driver_entry("can_5dof.toml")) as (_arm, driver):
        assert isinstance(driver, CanArmDriver)
        yield driver


def _drive(driver: CanArmDriver, node: int) -> Any:
    return next(d for d in driver._drives if d.id == node)


def test_can_frames_that_are_not_the_profiles_change_nothing(can_arm: CanArmDriver) -> None:
    """canopen dispatched a 29-bit or CAN FD frame with a profile COB-ID, and a heartbeat of any length, to the
    driver's callbacks; the driver counted them as ignored and used them anyway."""
    drive = _drive(can_arm, 3)
    before = (drive.statusword, drive.position, drive.hb_count, drive.nmt_state)
    ignored = can_arm.counters.ignored_frames
    for msg in (can.Message(arbitration_id=0x183, data=bytes(6), is_extended_id=True),
                can.Message(arbitration_id=0x183, data=bytes(8), is_fd=True, is_extended_id=False),
                can.Message(arbitration_id=0x703, data=b"\x00\x00", is_extended_id=False),
                can.Message(arbitration_id=0x703, data=b"\x00", is_extended_id=True)):
        deliver(can_arm, msg)
    assert (drive.statusword, drive.position, drive.hb_count, drive.nmt_state) == before
    assert can_arm.counters.ignored_frames == ignored + 4


def test_can_a_frame_on_the_hosts_rpdo_cob_id_does_not_change_what_it_sends(can_arm: CanArmDriver) -> None:
    """canopen subscribes the host's own RPDO maps: one 8-byte frame from another node on 0x201 made the host
    send 8-byte RPDO1s from then on, which the drive ignores (it stopped following)."""
    deliver(can_arm, can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False))
    assert len(_drive(can_arm, 1).rpdo.data) == 6
    target = can_arm.read().positions + 0.05
    for _ in range(40):
        can_arm.write(target, 0.02)
        state = can_arm.read()
    np.testing.assert_allclose(state.positions, target, atol=1e-3)


def test_can_a_heartbeat_with_no_nmt_state_does_not_break_nmt_commands(can_arm: CanArmDriver) -> None:
    """A heartbeat with state 0x7D: canopen stored it, and its next NMT command to that node failed looking the
    state's name up (KeyError: 125), so recover() could not start the drive again."""
    deliver(can_arm, can.Message(arbitration_id=0x704, data=b"\x7d", is_extended_id=False))
    assert _drive(can_arm, 4).nmt_state != 0x7D
    can_arm.emergency_stop()
    can_arm.recover()
    can_arm.enable()
    assert can_arm.read().faults == () and can_arm.state is Lifecycle.ACTIVE


# --- socketcand server ---------------------------------------------------------------------------------------------


def test_socketcand_a_number_of_5000_digits_is_bad_arguments_not_a_dropped_client() -> None:
    """`< statistics 999...9 >` (5000 digits): int() refuses more than 4300 digits with a ValueError, which ended
    the client's reader thread (logged as a server bug) instead of being ignored as bad arguments."""
    with SocketcandServer("finding-digits") as server, socket.create_connection(("127.0.0.1", server.port), 5) as sock:
        assert sock.recv(64) == b"< hi >"
        sock.sendall(b"< open finding-digits >")
        assert sock.recv(64) == b"< ok >"
        sock.sendall(b"< controlmode >")
        assert sock.recv(64) == b"< ok >"
        sock.sendall(b"< statistics " + b"9" * 5000 + b" >< echo >")
        assert sock.recv(64) == b"< echo >"
        assert server.stats.malformed == 1


# --- recordings ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, Any]:
    path = sample_recording(tmp_path_factory.mktemp("finding") / "sample.mcap")
    return path.read_bytes(), read_recording(path)


def _records(data: bytes, opcode: int) -> list[tuple[int, int]]:
    return [(offset, length) for offset, length in record_offsets(data) if data[offset] == opcode]


def _damaged(tmp_path: Path, data: bytes, at: int, value: int) -> Path:
    out = bytearray(data)
    out[at] = value
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(out))
    return path


def test_recording_a_damaged_summary_is_not_trusted(sample: tuple[bytes, Any], tmp_path: Path) -> None:
    """A flipped bit in the summary's channel or schema records gave a complete read with another topic or other
    decoded values (mcap does not check the footer's summary CRC)."""
    data, truth = sample
    offset, _ = _records(data, 0x04)[0]  # the summary's first channel record: its topic string
    path = _damaged(tmp_path, data, offset + 9 + 2 + 2 + 4 + 1, data[offset + 9 + 2 + 2 + 4 + 1] ^ 0x20)
    with pytest.raises(RecordingError, match="damaged"):
        read_recording(path)
    salvaged = read_recording(path, recover=True)
    assert salvaged.counts == truth.counts and "summary section is damaged" in (salvaged.salvage or "")


def test_recording_a_damaged_attachment_is_refused(sample: tuple[bytes, Any], tmp_path: Path) -> None:
    """Attachment CRCs were never checked (mcap skips them): a flipped bit in bench.toml read back as complete."""
    data, truth = sample
    offset, length = _records(data, 0x09)[0]
    path = _damaged(tmp_path, data, offset + 9 + length - 6, data[offset + 9 + length - 6] ^ 0x01)
    with pytest.raises(RecordingError, match="attachment"):
        read_recording(path)
    salvaged = read_recording(path, recover=True)
    assert len(salvaged.attachments) == len(truth.attachments) - 1 and salvaged.counts == truth.counts
    zeroed = bytearray(data)  # a zero-filled CRC (a block lost in a crash) is damage in a Recorder's file
    zeroed[offset + 9 + length - 4:offset + 9 + length] = bytes(4)
    (tmp_path / "zeroed.mcap").write_bytes(bytes(zeroed))
    with pytest.raises(RecordingError, match="attachment"):
        read_recording(tmp_path / "zeroed.mcap")


def test_recording_a_chunk_opcode_turned_footer_or_message_index_turned_message(sample: tuple[bytes, Any],
                                                                                 tmp_path: Path) -> None:
    """A chunk's opcode flipped to a footer's (0x06 -> 0x02) made the salvage stop there and call the file
    complete; a message index's flipped to a message's (0x07 -> 0x05) put a garbage message in the salvage."""
    data, truth = sample
    second_chunk = _records(data, 0x06)[1][0]
    with pytest.raises(RecordingError, match="footer record"):
        read_recording(_damaged(tmp_path, data, second_chunk, 0x02))
    index = _records(data, 0x07)[0][0]
    salvaged = read_recording(_damaged(tmp_path, data, index, 0x05), recover=True)
    assert salvaged.counts == truth.counts and "outside any chunk" in (salvaged.salvage or "")
    unknown = _records(data, 0x06)[0][0]  # a chunk with an unknown opcode is skipped: the counts tell
    with pytest.raises(RecordingError, match="the summary counts"):
        read_recording(_damaged(tmp_path, data, unknown, 0x46))


# --- bench and scenario files ----------------------------------------------------------------------------------------


def test_config_a_file_that_is_not_utf8_is_one_line(tmp_path: Path) -> None:
    """tomllib decodes before it parses: invalid UTF-8 raised UnicodeDecodeError, not a BenchConfigError."""
    path = tmp_path / "bench.toml"
    path.write_bytes(builtin_config("pulse_card_5dof.toml").read_bytes().replace(b"pulse card", b"pulse \xff card"))
    with pytest.raises(BenchConfigError, match="not UTF-8 text"):
        load_bench(path)


def test_config_a_work_cell_name_too_long_for_a_path_is_one_line(tmp_path: Path) -> None:
    """A 5000-character work cell: Path.is_file() raised OSError (file name too long) out of the validator."""
    path = tmp_path / "scenario.toml"
    path.write_text(f'[scenario]\nworkcell = "{"x" * 5000}"\n')
    with pytest.raises(ConfigFileError, match=r"scenario\.workcell"):
        load_scenario(path)


def test_config_a_negative_seed_is_refused_at_load(tmp_path: Path) -> None:
    """seed = -1 loaded, and the run then failed in numpy (default_rng takes no negative seed)."""
    path = tmp_path / "scenario.toml"
    path.write_text("[scenario]\nseed = -1\n")
    with pytest.raises(ConfigFileError, match=r"scenario\.seed"):
        load_scenario(path)


# --- model files -------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory: pytest.TempPathFactory) -> model_fuzz.SavedModel:
    path = tmp_path_factory.mktemp("model") / "m.npz"
    return model_fuzz.SavedModel(model_fuzz.trained_model(model_fuzz.FcmacTs), path)


@pytest.mark.parametrize(("key", "value", "why"), [
    (("memory",), 2**40, "parameters have shape"),  # MemoryError (96 TiB) out of the loader
    (("inputs", "element_width"), [1e-300, 1e-300], "its tables would take"),  # MemoryError, or gigabytes made
    (("inputs", "block_elements"), 2**64, "corrupted header"),  # OverflowError in numpy
    (("kind",), ["fcmac_ts"], "unknown model kind"),  # TypeError: unhashable list
])
def test_model_a_header_value_is_one_line(saved_model: model_fuzz.SavedModel, tmp_path: Path,
                                          key: tuple[str, ...], value: Any, why: str) -> None:
    header = copy.deepcopy(saved_model.header)
    table = header
    for name in key[:-1]:
        table = table[name]
    table[key[-1]] = value
    path = tmp_path / "model.npz"
    path.write_bytes(model_fuzz.npz_bytes(header, saved_model.parameters))
    with pytest.raises(ModelFileError, match=why):
        load_model(path)


def test_model_an_entry_read_only_in_part_still_has_its_crc_checked(saved_model: model_fuzz.SavedModel,
                                                                     tmp_path: Path) -> None:
    """numpy reads an entry only as far as its array, so zipfile checks its CRC only if that is the entry's end:
    damaged parameters followed by more bytes (the fuzzer's: an entry whose size field was grown) loaded."""

    def npy(array: np.ndarray) -> bytes:
        out = io.BytesIO()
        np.save(out, array)
        return out.getvalue()

    parameters = saved_model.parameters.copy()
    parameters[0, 0, 0, 0] += 1.0
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("header.npy", npy(np.frombuffer(json.dumps(saved_model.header).encode(), np.uint8)))
        archive.writestr("parameters.npy", npy(parameters) + random.Random(0).randbytes(100_000))
    data = bytearray(out.getvalue())
    data[data.rfind(b"PK\x01\x02") + 16] ^= 1  # the CRC of parameters.npy in the central directory
    path = tmp_path / "model.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match=r"CRC of its parameters\.npy entry fails"):
        load_model(path)
