"""What fuzzing the parsers found (benchmarks/fuzzing/), one regression test each, with the input that showed it.

Each test feeds the parser the kind of input the fuzzer found and requires the documented outcome: a
clean rejection with the parser's own error, garbage not taken as valid, a valid input not lost.
"""

from __future__ import annotations

import random
import struct

import pytest

from benchmarks.fuzzing.dynamixel_replies import IDS, loop_bus, status
from benchmarks.fuzzing.protocol_fuzz import unregister
from benchmarks.fuzzing.pulse_card_driver import FuzzedCard, fuzzed_driver
from drivers import DeviceTimeout
from drivers.dynamixel.bus import BlockRead
from drivers.dynamixel.driver import STATE_LENGTH, STATE_START
from drivers.dynamixel.port import Protocol2Handler
from sim_backends.dynamixel.dispatch import Dispatcher
from sim_backends.dynamixel.packet import PacketParser, encode_packet
from sim_backends.dynamixel.servo import Servo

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
