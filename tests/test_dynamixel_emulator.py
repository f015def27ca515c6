"""The emulated Dynamixel bus against the real dynamixel-sdk and the e-manual, through a real pty.

dynamixel-sdk's own PortHandler opens the pty slave path; raw packets are built here with
struct + anycrc and sent with pyserial. Lockstep buses move one period per Goal Position write,
so trajectories are exact; real-time checks use generous bounds.
"""

from __future__ import annotations

import itertools
import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import anycrc
import pytest
import serial
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupBulkWrite,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

from sim_backends.dynamixel import DynamixelBusEmulator, DynamixelFaultPlan, ScheduledHardwareError, ServoSpec
from sim_backends.dynamixel.motion import ACCELERATION_UNIT, VELOCITY_UNIT

CRC = anycrc.Model("CRC16-BUYPASS")
ROOT = Path(__file__).resolve().parents[1]
PH = PacketHandler(2.0)

TORQUE, LED, SRL, HW_ERROR, WATCHDOG = 64, 65, 68, 70, 98
GOAL_CURRENT, PROFILE_ACC, PROFILE_VEL, GOAL_POS = 102, 108, 112, 116
MOVING, MOVING_STATUS, PRESENT_CURRENT, PRESENT_VEL, PRESENT_POS = 122, 123, 126, 128, 132
OPERATING_MODE, SHUTDOWN, RETURN_DELAY, BAUD = 11, 63, 9, 8
RESULT_FAIL, INSTRUCTION, CRC_ERR, DATA_RANGE, DATA_LENGTH, DATA_LIMIT, ACCESS, ALERT = 1, 2, 3, 4, 5, 6, 7, 0x80
KINDS = {"input_voltage": 0x01, "overheating": 0x04, "motor_encoder": 0x08, "electrical_shock": 0x10,
         "overload": 0x20}


def raw_packet(pid: int, inst: int, params: bytes = b"") -> bytes:
    frame = b"\xff\xff\xfd\x00" + struct.pack("<BH", pid, len(params) + 3) + bytes((inst,)) + params
    return frame + struct.pack("<H", CRC.calc(frame))


def signed32(v: int) -> int:
    return v - (1 << 32) if v & 0x80000000 else v


def signed16(v: int) -> int:
    return v - (1 << 16) if v & 0x8000 else v


@pytest.fixture
def make_bus() -> Iterator[Callable[..., DynamixelBusEmulator]]:
    made: list[DynamixelBusEmulator] = []

    def make(servos=(1, 2, 3, 4, 5, 6), **kw) -> DynamixelBusEmulator:
        bus = DynamixelBusEmulator([s if isinstance(s, ServoSpec) else ServoSpec(s) for s in servos], **kw).start()
        made.append(bus)
        return bus

    yield make
    for bus in made:
        assert bus.error is None, bus.error
        bus.stop()


@pytest.fixture
def connect() -> Iterator[Callable[..., PortHandler]]:
    ports: list[PortHandler] = []

    def open_port(bus: DynamixelBusEmulator, baudrate: int = 1_000_000) -> PortHandler:
        port = PortHandler(bus.device_path)
        assert port.openPort() and port.setBaudRate(baudrate)
        ports.append(port)
        return port

    yield open_port
    for port in ports:
        port.closePort()


@pytest.fixture
def raw() -> Iterator[Callable[..., serial.Serial]]:
    opened: list[serial.Serial] = []

    def open_raw(bus: DynamixelBusEmulator, baudrate: int = 1_000_000) -> serial.Serial:
        ser = serial.Serial(bus.device_path, baudrate, timeout=0.2)
        opened.append(ser)
        return ser

    yield open_raw
    for ser in opened:
        ser.close()


def exchange(ser: serial.Serial, wire: bytes, expect: int, timeout: float = 0.3) -> bytes:
    """Send ``wire`` raw and collect up to ``expect`` reply bytes (fewer on timeout)."""
    ser.reset_input_buffer()
    ser.write(wire)
    got, deadline = b"", time.monotonic() + timeout
    while len(got) < expect and time.monotonic() < deadline:
        got += ser.read(expect - len(got))
    return got


def write(port: PortHandler, sid: int, address: int, value: int, size: int) -> int:
    """Write through the SDK; the status packet's error byte (asserting communication worked)."""
    fn = {1: PH.write1ByteTxRx, 2: PH.write2ByteTxRx, 4: PH.write4ByteTxRx}[size]
    result, error = fn(port, sid, address, value)
    assert result == COMM_SUCCESS, PH.getTxRxResult(result)
    return error


def read(port: PortHandler, sid: int, address: int, size: int) -> tuple[int, int]:
    """(value, error byte) read through the SDK, signed for 2- and 4-byte items."""
    fn = {1: PH.read1ByteTxRx, 2: PH.read2ByteTxRx, 4: PH.read4ByteTxRx}[size]
    value, result, error = fn(port, sid, address)
    assert result == COMM_SUCCESS, PH.getTxRxResult(result)
    return {1: value, 2: signed16(value), 4: signed32(value)}[size], error


def sync_goals(port: PortHandler, goals: dict[int, int]) -> None:
    group = GroupSyncWrite(port, PH, GOAL_POS, 4)
    for sid, goal in goals.items():
        assert group.addParam(sid, list(struct.pack("<i", goal)))
    assert group.txPacket() == COMM_SUCCESS


def torque_on(port: PortHandler, ids) -> None:
    group = GroupSyncWrite(port, PH, TORQUE, 1)
    for sid in ids:
        group.addParam(sid, [1])
    assert group.txPacket() == COMM_SUCCESS


# --------------------------------------------------------------------------- wire format, e-manual examples


def test_ping_returns_model_number_1020(make_bus, connect) -> None:
    bus = make_bus()
    port = connect(bus)
    for sid in range(1, 7):
        model, result, error = PH.ping(port, sid)
        assert (model, result, error) == (1020, COMM_SUCCESS, 0)
    assert PH.ping(port, 9)[1] == COMM_RX_TIMEOUT
    found, result = PH.broadcastPing(port)
    assert result == COMM_SUCCESS and sorted(found) == [1, 2, 3, 4, 5, 6]
    assert all(v == [1020, 52] for v in found.values())


def test_emanual_ping_is_answered_byte_for_byte(make_bus, raw) -> None:
    bus = make_bus([ServoSpec(1, firmware=38), 2])
    ser = raw(bus)
    reply = exchange(ser, bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E"), 14)
    body = bytes.fromhex("FF FF FD 00 01 07 00 55 00 FC 03 26")
    assert reply == body + struct.pack("<H", CRC.calc(body))
    # The e-manual's own example servo (XM430-W210: Model Number 1030) gives its published CRC.
    with bus.lock:
        bus.servo(1).poke("Model Number", 1030)
    assert exchange(ser, bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E"), 14) == bytes.fromhex(
        "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")


def test_emanual_read_sync_read_and_fast_sync_read_examples(make_bus, raw) -> None:
    bus = make_bus([ServoSpec(1, shaft=166), ServoSpec(2, shaft=2079), ServoSpec(3, shaft=166),
                    ServoSpec(7, shaft=2079), ServoSpec(4, shaft=1023)])
    ser = raw(bus)
    assert exchange(ser, bytes.fromhex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"), 15) == bytes.fromhex(
        "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")
    assert exchange(ser, bytes.fromhex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"), 30) == bytes.fromhex(
        "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0 FF FF FD 00 02 08 00 55 00 1F 08 00 00 BA BE")
    fast = exchange(ser, bytes.fromhex("FF FF FD 00 FE 0A 00 8A 84 00 04 00 03 07 04 20 F2"), 32)
    assert fast == bytes.fromhex("FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08 00 07 1F 08 00 00 16 CA"
                                 " 00 04 FF 03 00 00 D1 9E")


def test_status_packet_holding_ff_ff_fd_arrives_stuffed_and_the_sdk_decodes_it(make_bus, connect, raw) -> None:
    bus = make_bus([ServoSpec(1, settings={"Operating Mode": 4})])  # Extended Position: negative goals
    port = connect(bus)
    value = struct.unpack("<i", bytes.fromhex("FF FF FD FF"))[0]  # -131073
    assert write(port, 1, GOAL_POS, value & 0xFFFFFFFF, 4) == 0
    ser = raw(bus)
    reply = exchange(ser, raw_packet(1, 0x02, struct.pack("<HH", GOAL_POS, 4)), 16)
    assert reply[7:-2] == bytes.fromhex("55 00 FF FF FD FD FF")
    assert struct.unpack_from("<H", reply, 5)[0] == 9  # LEN counts the stuffed byte
    assert struct.unpack_from("<H", reply, 14)[0] == CRC.calc(reply[:14])
    assert read(port, 1, GOAL_POS, 4) == (value, 0)


def test_broadcast_ping_answers_in_id_order(make_bus, raw) -> None:
    bus = make_bus([4, 1, 6, 2, 5, 3])
    ser = raw(bus)
    reply = exchange(ser, bytes.fromhex("FF FF FD 00 FE 03 00 01 31 42"), 6 * 14)
    assert [reply[i + 4] for i in range(0, len(reply), 14)] == [1, 2, 3, 4, 5, 6]


# --------------------------------------------------------------------------- group reads and writes


def test_sync_write_then_sync_read_round_trip_of_six_servos(make_bus, connect) -> None:
    bus = make_bus()
    port = connect(bus)
    torque_on(port, range(1, 7))
    goals = {sid: 2048 + 20 * sid - 70 for sid in range(1, 7)}  # within one period at Velocity Limit
    sync_goals(port, goals)
    reader = GroupSyncRead(port, PH, PRESENT_POS, 4)
    for sid in goals:
        reader.addParam(sid)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert {sid: signed32(reader.getData(sid, PRESENT_POS, 4)) for sid in goals} == goals
    assert reader.fastSyncRead() == COMM_SUCCESS
    assert {sid: signed32(reader.getData(sid, PRESENT_POS, 4)) for sid in goals} == goals
    with bus.lock:
        assert [round(bus.servo(sid).shaft) for sid in goals] == list(goals.values())
        assert bus.stats.periods == 1


def test_bulk_write_and_bulk_read(make_bus, connect) -> None:
    bus = make_bus([1, 2, 3])
    port = connect(bus)
    writer = GroupBulkWrite(port, PH)
    assert writer.addParam(1, LED, 1, [1])
    assert writer.addParam(2, PROFILE_VEL, 4, list(struct.pack("<I", 77)))
    assert writer.addParam(3, RETURN_DELAY, 1, [5])
    assert writer.txPacket() == COMM_SUCCESS
    reader = GroupBulkRead(port, PH)
    assert reader.addParam(1, LED, 1) and reader.addParam(2, PROFILE_VEL, 4) and reader.addParam(3, RETURN_DELAY, 1)
    assert reader.txRxPacket() == COMM_SUCCESS
    assert (reader.getData(1, LED, 1), reader.getData(2, PROFILE_VEL, 4), reader.getData(3, RETURN_DELAY, 1)) == (
        1, 77, 5)
    assert reader.fastBulkRead() == COMM_SUCCESS
    assert reader.getData(2, PROFILE_VEL, 4) == 77


def test_reg_write_and_broadcast_action_move_servos_together(make_bus, connect) -> None:
    bus = make_bus([1, 2])
    port = connect(bus)
    torque_on(port, (1, 2))
    for sid in (1, 2):
        result, error = PH.regWriteTxRx(port, sid, GOAL_POS, 4, list(struct.pack("<i", 2100)))
        assert (result, error) == (COMM_SUCCESS, 0)
        assert read(port, sid, 69, 1) == (1, 0)  # Registered Instruction
        assert read(port, sid, GOAL_POS, 4)[0] == 2048
    PH.action(port, 0xFE)
    assert [read(port, sid, PRESENT_POS, 4)[0] for sid in (1, 2)] == [2100, 2100]
    assert read(port, 1, 69, 1) == (0, 0)
    assert bus.stats.periods == 1


# --------------------------------------------------------------------------- status error codes


def test_instruction_error_for_unknown_instruction_and_action_without_reg_write(make_bus, connect, raw) -> None:
    bus = make_bus([1])
    port = connect(bus)
    packet = [0] * 10
    packet[4], packet[5], packet[7] = 1, 3, 0x50  # ID 1, LEN 3, an undefined instruction
    _, result, error = PH.txRxPacket(port, packet)
    assert (result, error) == (COMM_SUCCESS, INSTRUCTION)
    ser = raw(bus)
    reply = exchange(ser, raw_packet(1, 0x05), 11)  # ACTION with nothing registered
    assert reply[8] == INSTRUCTION


def test_crc_error_is_answered_by_the_addressed_servo_only(make_bus, raw) -> None:
    bus = make_bus([1, 2])
    ser = raw(bus)
    bad = bytearray(raw_packet(2, 0x02, struct.pack("<HH", PRESENT_POS, 4)))
    bad[-1] ^= 0x01
    reply = exchange(ser, bytes(bad), 11)
    assert reply[4] == 2 and reply[8] == CRC_ERR and struct.unpack_from("<H", reply, 9)[0] == CRC.calc(reply[:9])
    bad_broadcast = bytearray(bytes.fromhex("FF FF FD 00 FE 03 00 01 31 42"))
    bad_broadcast[-2] ^= 0x10
    assert exchange(ser, bytes(bad_broadcast), 14, timeout=0.05) == b""
    assert bus.stats.crc_errors == 2


def test_data_length_limit_and_access_errors(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    assert write(port, 1, GOAL_POS, 1000, 2) == DATA_LENGTH  # 2 bytes of a 4-byte item
    assert write(port, 1, PRESENT_POS, 5, 4) == ACCESS  # read-only
    assert write(port, 1, 66, 1, 1) == ACCESS  # undefined address
    rx, result, error = PH.txRxPacket(port, [0, 0, 0, 0, 1, 7, 0, 2, 88, 2, 4, 0, 0, 0])  # READ 600: off the table
    assert (result, error, rx[5], len(rx)) == (COMM_SUCCESS, ACCESS, 4, 11)  # Access Error, no parameters
    assert write(port, 1, OPERATING_MODE, 2, 1) == DATA_LIMIT  # no mode 2
    assert write(port, 1, TORQUE, 1, 1) == 0
    assert write(port, 1, GOAL_POS, 5000, 4) == DATA_LIMIT  # beyond Max Position Limit 4095: refused
    assert read(port, 1, GOAL_POS, 4) == (2048, 0)
    assert write(port, 1, GOAL_CURRENT, 1194, 2) == DATA_LIMIT
    assert write(port, 1, OPERATING_MODE, 5, 1) == ACCESS  # EEPROM locked while torque is on
    assert write(port, 1, TORQUE, 0, 1) == 0
    assert write(port, 1, OPERATING_MODE, 5, 1) == 0
    assert read(port, 1, OPERATING_MODE, 1) == (5, 0)
    assert write(port, 1, GOAL_POS, 5000, 4) == 0  # Current-based Position Control: multi-turn range


def test_result_fail_for_clear_while_moving(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    torque_on(port, [1])
    assert write(port, 1, PROFILE_VEL, 20, 4) == 0
    sync_goals(port, {1: 3000})  # far away, slowly: still moving after one period
    assert read(port, 1, MOVING, 1) == (1, 0)
    assert PH.clearMultiTurn(port, 1) == (COMM_SUCCESS, RESULT_FAIL)
    bus.advance(10.0)
    assert read(port, 1, MOVING, 1) == (0, 0)
    assert PH.clearMultiTurn(port, 1) == (COMM_SUCCESS, 0)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_hardware_error_alerts_drops_torque_until_reboot(make_bus, connect, kind: str) -> None:
    bus = make_bus([1, 2])
    port = connect(bus)
    assert write(port, 1, SHUTDOWN, 0x3D, 1) == 0  # every hardware error shuts down
    assert write(port, 1, LED, 1, 1) == 0
    torque_on(port, [1, 2])
    assert write(port, 1, PROFILE_VEL, 30, 4) == 0
    sync_goals(port, {1: 3500})
    assert bus.wait_idle()
    bus.inject_hardware_error(1, kind)
    stopped = read(port, 1, PRESENT_POS, 4)
    assert stopped[1] == ALERT
    assert read(port, 1, HW_ERROR, 1) == (KINDS[kind], ALERT)
    assert read(port, 1, TORQUE, 1) == (0, ALERT)
    assert PH.ping(port, 1)[2] == ALERT
    assert PH.ping(port, 2)[2] == 0  # only the failed servo alerts
    sync_goals(port, {1: 3500, 2: 2100})
    assert read(port, 1, PRESENT_POS, 4) == stopped  # torque off: the shaft stays
    assert write(port, 1, TORQUE, 1, 1) == RESULT_FAIL | ALERT  # refused until REBOOT
    assert PH.reboot(port, 1) == (COMM_SUCCESS, ALERT)  # answered before the reboot
    assert read(port, 1, HW_ERROR, 1) == (0, 0)
    assert read(port, 1, LED, 1) == (0, 0)  # RAM back to defaults
    assert read(port, 1, SHUTDOWN, 1) == (0x3D, 0)  # EEPROM kept
    assert write(port, 1, TORQUE, 1, 1) == 0
    assert bus.stats.hardware_errors_injected == 1


def test_default_shutdown_keeps_torque_on_input_voltage_errors_and_a_scheduled_overload(make_bus, connect) -> None:
    plan = DynamixelFaultPlan(hardware_errors=[ScheduledHardwareError(2, "overload", at_s=0.05)])
    bus = make_bus([1, 2], faults=plan)
    port = connect(bus)
    torque_on(port, [1, 2])
    assert bus.wait_idle()
    bus.inject_hardware_error(1, "input_voltage")  # not in the default Shutdown (52): no shutdown
    assert read(port, 1, TORQUE, 1) == (1, ALERT)
    assert read(port, 1, HW_ERROR, 1) == (0x01, ALERT)
    assert read(port, 1, 144, 2)[0] < read(port, 1, 34, 2)[0]  # Present Input Voltage below the limit
    for _ in range(2):
        sync_goals(port, {1: 2048, 2: 2048})
    assert read(port, 2, HW_ERROR, 1) == (0, 0)
    sync_goals(port, {1: 2048, 2: 2048})  # t = 0.06 s
    assert read(port, 2, HW_ERROR, 1) == (0x20, ALERT)
    assert plan.hardware_errors_injected == 2  # the hook's and the plan's


def test_data_range_error_after_the_bus_watchdog_trips_in_lockstep(make_bus, connect) -> None:
    bus = make_bus([1, 2])
    port = connect(bus)
    torque_on(port, [1, 2])
    assert write(port, 1, WATCHDOG, 1, 1) == 0  # 20 ms: servo 1 is written every 20 ms period
    assert write(port, 2, WATCHDOG, 3, 1) == 0  # 60 ms
    assert write(port, 2, PROFILE_VEL, 10, 4) == 0
    assert write(port, 2, GOAL_POS, 3000, 4) == 0  # a slow move, goal far away
    positions = []
    for _ in range(4):
        sync_goals(port, {1: 2048})  # servo 2 left out
        assert bus.wait_idle()
        positions.append(bus.servo(2).shaft)
    assert read(port, 1, WATCHDOG, 1) == (1, 0)
    assert read(port, 2, WATCHDOG, 1) == (0xFF, 0)  # -1: Bus Watchdog Error
    stop = read(port, 2, PRESENT_POS, 4)[0]
    assert read(port, 2, GOAL_POS, 4)[0] == stop  # goal = present
    assert positions[1] == positions[2] == positions[3] > positions[0]  # stopped at the deadline, t = 60 ms
    assert stop == round(2048 + 10 * VELOCITY_UNIT * 0.060)
    assert write(port, 2, GOAL_POS, 3000, 4) == DATA_RANGE
    assert write(port, 2, WATCHDOG, 0, 1) == 0
    assert write(port, 2, GOAL_POS, 3000, 4) == 0
    bus.advance(0.1)
    assert read(port, 2, PRESENT_POS, 4)[0] > stop


def test_bus_watchdog_on_the_wall_clock(make_bus, connect) -> None:
    bus = make_bus([1], mode="realtime")
    port = connect(bus)
    torque_on(port, [1])
    assert write(port, 1, PROFILE_VEL, 10, 4) == 0
    assert write(port, 1, GOAL_POS, 4000, 4) == 0
    assert write(port, 1, WATCHDOG, 1, 1) == 0
    time.sleep(0.15)
    with bus.lock:
        tripped, shaft = bus.servo(1).watchdog_tripped, bus.servo(1).shaft
    assert tripped
    time.sleep(0.05)
    assert bus.servo(1).shaft == shaft  # stopped
    assert read(port, 1, WATCHDOG, 1) == (0xFF, 0)
    assert read(port, 1, MOVING, 1) == (0, 0)


# --------------------------------------------------------------------------- motion


def _trajectory(port: PortHandler, bus: DynamixelBusEmulator, goal: int, periods: int) -> list[tuple[int, ...]]:
    """Write ``goal`` every period and fast-sync-read position, velocity, current, Moving: one row each."""
    reader = GroupSyncRead(port, PH, PRESENT_CURRENT, 10)  # Present Current, Velocity, Position
    reader.addParam(1)
    rows = []
    for _ in range(periods):
        sync_goals(port, {1: goal})
        assert reader.fastSyncRead() == COMM_SUCCESS
        rows.append((signed32(reader.getData(1, PRESENT_POS, 4)), signed32(reader.getData(1, PRESENT_VEL, 4)),
                     signed16(reader.getData(1, PRESENT_CURRENT, 2)), read(port, 1, MOVING, 1)[0],
                     bus.servo(1).shaft))
    return rows


def test_profile_velocity_and_acceleration_limits_and_whole_counts(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    torque_on(port, [1])
    assert write(port, 1, PROFILE_VEL, 50, 4) == 0
    assert write(port, 1, PROFILE_ACC, 20, 4) == 0
    rows = _trajectory(port, bus, 3048, 90)
    dt = bus.period_s
    vmax, amax = 50 * VELOCITY_UNIT, 20 * ACCELERATION_UNIT
    arrival = next(i for i, r in enumerate(rows) if r[0] == 3048)
    assert arrival == pytest.approx((1000 / vmax + vmax / amax) / dt, abs=1.5)
    assert max(abs(r[1]) for r in rows) == 50
    velocities = [0] + [r[1] for r in rows]
    assert max(abs(b - a) for a, b in itertools.pairwise(velocities)) <= amax * dt / VELOCITY_UNIT + 1
    positions = [2048] + [r[0] for r in rows]
    assert max(b - a for a, b in itertools.pairwise(positions)) <= vmax * dt + 1
    assert all(r[3] == 1 for r in rows[: arrival - 1]) and rows[-1][3] == 0
    assert rows[-1][:2] == (3048, 0)
    fractional = [r for r in rows if r[4] != int(r[4])]
    assert fractional and all(r[0] == round(r[4]) for r in fractional)  # Present Position: whole counts
    assert max(abs(r[2]) for r in rows) > 0  # accelerating takes current


def test_profile_velocity_zero_means_velocity_limit_and_never_faster(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    torque_on(port, [1])
    rows = _trajectory(port, bus, 4000, 10)
    per_period = 200 * VELOCITY_UNIT * bus.period_s  # Velocity Limit 200 (0.229 rpm units): 62.5 counts
    positions = [2048] + [r[0] for r in rows]
    assert {b - a for a, b in itertools.pairwise(positions)} <= {int(per_period), int(per_period) + 1}
    assert {r[1] for r in rows} == {200}
    assert write(port, 1, PROFILE_VEL, 5000, 4) == 0  # above Velocity Limit: capped to it
    rows = _trajectory(port, bus, 0, 10)
    assert min(r[1] for r in rows) == -200


def test_present_position_is_the_shaft_within_one_turn_plus_homing_offset(make_bus, connect) -> None:
    bus = make_bus([ServoSpec(1, shaft=5000.0), ServoSpec(2, shaft=2048.0, settings={"Drive Mode": 1})])
    port = connect(bus)
    assert read(port, 1, PRESENT_POS, 4)[0] == 5000 - 4096  # turns dropped at power-on
    assert write(port, 1, 20, 100, 4) == 0  # Homing Offset
    assert read(port, 1, PRESENT_POS, 4)[0] == 904 + 100
    torque_on(port, [1, 2])
    sync_goals(port, {1: 1030, 2: 2000})
    assert bus.wait_idle()
    with bus.lock:
        assert bus.servo(1).shaft == 5000 + 26  # Goal Position counts from the offset home
        assert bus.servo(2).shaft == 2048 + 48  # Reverse Mode: positions count the other way
    assert read(port, 2, PRESENT_POS, 4)[0] == 2000


def test_lockstep_is_deterministic(make_bus, connect) -> None:
    def run() -> list[tuple[int, ...]]:
        bus = make_bus([1])
        port = connect(bus)
        torque_on(port, [1])
        assert write(port, 1, PROFILE_VEL, 80, 4) == 0
        assert write(port, 1, PROFILE_ACC, 30, 4) == 0
        return _trajectory(port, bus, 3000, 15) + _trajectory(port, bus, 1500, 25)  # override mid-move

    assert run() == run()


def test_obstruction_squeezes_at_goal_current_in_current_based_position_mode(make_bus, connect) -> None:
    bus = make_bus([ServoSpec(1, settings={"Operating Mode": 5})])
    port = connect(bus)
    assert write(port, 1, GOAL_CURRENT, 200, 2) == 0
    assert write(port, 1, PROFILE_VEL, 30, 4) == 0
    torque_on(port, [1])
    assert bus.wait_idle()
    bus.block(1, 2148)
    rows = _trajectory(port, bus, 2600, 30)
    assert max(r[4] for r in rows) == 2148  # the shaft cannot pass the object
    currents = [r[2] for r in rows]
    assert currents[-1] == 200 and max(currents) == 200  # squeezes at Goal Current, no harder
    assert any(0 < c < 200 for c in currents)  # rising toward it
    assert read(port, 1, MOVING_STATUS, 1)[0] & 0x09 == 0x08  # following error, not in position
    bus.block(1, None)  # the object is gone: the jaw closes on
    rows = _trajectory(port, bus, 2600, 60)
    assert rows[-1][:3] == (2600, 0, 0)


def test_obstruction_in_position_mode_reaches_current_limit(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    assert write(port, 1, 38, 600, 2) == 0  # Current Limit
    torque_on(port, [1])
    assert bus.wait_idle()
    bus.block(1, 1900)
    rows = _trajectory(port, bus, 1500, 20)
    assert min(r[4] for r in rows) == 1900
    assert rows[-1][2] == -600  # pushing the other way, held at Current Limit


# --------------------------------------------------------------------------- bus behaviour


def test_silent_servo_times_out_within_a_bounded_time(make_bus, connect) -> None:
    bus = make_bus([1, 2, 3])
    port = connect(bus)
    bus.set_silent(2)
    start = time.monotonic()
    assert PH.ping(port, 2)[1] == COMM_RX_TIMEOUT
    assert time.monotonic() - start < 0.25
    assert PH.ping(port, 3)[1] == COMM_SUCCESS
    assert bus.stats.ignored_silent >= 1
    bus.set_silent(2, False)
    assert PH.ping(port, 2)[1] == COMM_SUCCESS


def _ping_outcomes(bus: DynamixelBusEmulator, port: PortHandler, n: int) -> list[tuple[int, int]]:
    return [PH.ping(port, 1 + i % 3)[1:] for i in range(n)]


def test_wire_faults_are_seeded_and_counted(make_bus, connect) -> None:
    def run() -> tuple[list[tuple[int, int]], DynamixelFaultPlan]:
        plan = DynamixelFaultPlan(seed=11, drop_tx=0.1, corrupt_tx=0.1, truncate_tx=0.1)
        bus = make_bus([1, 2, 3], faults=plan)
        return _ping_outcomes(bus, connect(bus), 40), plan

    first, plan = run()
    second, _ = run()
    assert first == second  # same seed, same faults
    failed = sum(result != COMM_SUCCESS for result, _ in first)
    assert min(plan.dropped_tx, plan.corrupted_tx, plan.truncated_tx) > 0
    assert failed == plan.dropped_tx + plan.corrupted_tx + plan.truncated_tx


def test_one_shot_faults(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    with bus.lock:
        bus.faults.drop_next_tx()
    assert PH.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert PH.ping(port, 1)[1] == COMM_SUCCESS
    with bus.lock:
        bus.faults.drop_next_rx()
    assert PH.write1ByteTxRx(port, 1, LED, 1)[0] == COMM_RX_TIMEOUT
    assert read(port, 1, LED, 1) == (0, 0)  # the lost write never happened
    with bus.lock:
        bus.faults.corrupt_next_rx()
    _, result, error = PH.read1ByteTxRx(port, 1, LED)
    assert result != COMM_SUCCESS or error == CRC_ERR
    st = bus.stats
    assert (st.dropped_tx, st.dropped_rx, st.corrupted_rx) == (1, 1, 1)


def test_status_return_level(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    assert write(port, 1, SRL, 1, 1) == 0
    assert PH.write1ByteTxRx(port, 1, LED, 1)[0] == COMM_RX_TIMEOUT  # executed, not answered
    assert read(port, 1, LED, 1) == (1, 0)
    assert PH.write1ByteTxRx(port, 1, SRL, 0)[0] == COMM_RX_TIMEOUT
    assert PH.read1ByteTxRx(port, 1, LED)[1] == COMM_RX_TIMEOUT
    assert PH.ping(port, 1)[:2] == (1020, COMM_SUCCESS)  # PING is always answered


def test_return_delay_time_is_a_real_delay_in_realtime(make_bus, connect) -> None:
    bus = make_bus([ServoSpec(1, settings={"Return Delay Time": 0}), ServoSpec(2, settings={"Return Delay Time": 254})],
                   mode="realtime")
    port = connect(bus)

    def fastest(sid: int) -> float:
        best = 1.0
        for _ in range(15):
            start = time.perf_counter()
            assert PH.ping(port, sid)[1] == COMM_SUCCESS
            best = min(best, time.perf_counter() - start)
        return best

    quick, delayed = fastest(1), fastest(2)
    assert delayed >= 508e-6
    assert delayed - quick > 300e-6


def test_secondary_id_executes_without_answering(make_bus, connect) -> None:
    bus = make_bus([ServoSpec(1, settings={"Secondary(Shadow) ID": 10}),
                    ServoSpec(2, settings={"Secondary(Shadow) ID": 10}), 3])
    port = connect(bus)
    assert PH.write1ByteTxRx(port, 10, LED, 1)[0] == COMM_RX_TIMEOUT
    assert [read(port, sid, LED, 1)[0] for sid in (1, 2, 3)] == [1, 1, 0]
    PH.write1ByteTxRx(port, 10, RETURN_DELAY, 0)  # EEPROM cannot be written through a Secondary ID
    assert read(port, 1, RETURN_DELAY, 1)[0] == 250


def test_factory_reset_keeps_id_and_baud_with_option_2(make_bus, connect) -> None:
    bus = make_bus([ServoSpec(3, settings={"Return Delay Time": 0})])
    port = connect(bus)
    assert PH.factoryReset(port, 0xFE, 0xFF)[0] == COMM_SUCCESS  # Reset All from broadcast: not executed
    assert read(port, 3, RETURN_DELAY, 1) == (0, 0)
    assert PH.factoryReset(port, 3, 0x02) == (COMM_SUCCESS, 0)
    assert read(port, 3, RETURN_DELAY, 1) == (250, 0)


def test_baud_rate_rule(make_bus, connect) -> None:
    bus = make_bus([1, ServoSpec(2, baudrate=1), 3])  # servo 2 at 57,600 bit/s
    found = {}
    for rate in (57_600, 115_200, 1_000_000):
        port = connect(bus, rate)
        found[rate] = [sid for sid in (1, 2, 3) if PH.ping(port, sid)[1] == COMM_SUCCESS]
        port.closePort()
    assert found == {57_600: [2], 115_200: [], 1_000_000: [1, 3]}
    assert bus.stats.baud_mismatch_bytes > 0
    port = connect(bus)
    assert write(port, 1, BAUD, 2, 1) == 0  # answered at the old rate ...
    assert PH.ping(port, 1)[1] == COMM_RX_TIMEOUT  # ... then deaf to it
    assert port.setBaudRate(115_200)
    assert PH.ping(port, 1)[:2] == (1020, COMM_SUCCESS)


# --------------------------------------------------------------------------- robustness


def test_fuzzed_stream_through_the_pty_leaves_the_bus_answering(make_bus, raw, connect) -> None:
    bus = make_bus([1, 2, 3])
    ser = raw(bus)
    rng = random.Random(99)
    safe = (0x01, 0x02, 0x03, 0x04, 0x05, 0x08, 0x82, 0x8A, 0x92, 0x9A, 0x33)
    sent = 0
    for _ in range(60):
        burst = bytearray()
        for _ in range(50):
            sid = rng.choice((1, 2, 3, 0xFE, 40))
            inst = rng.choice(safe)
            if inst in (0x03, 0x04):  # RAM writes only: the stream must not re-address the bus
                params = struct.pack("<H", rng.randrange(64, 150)) + os.urandom(rng.randrange(1, 6))
            elif inst in (0x82, 0x8A):
                params = struct.pack("<HH", rng.randrange(0, 160), rng.randrange(0, 8)) + bytes((1, 2, 3))
            elif inst in (0x92, 0x9A):
                params = b"".join(bytes((i,)) + struct.pack("<HH", rng.randrange(160), rng.randrange(6))
                                  for i in (1, 3))
            else:
                params = struct.pack("<HH", rng.randrange(0, 200), rng.randrange(0, 8))
            pkt = bytearray(raw_packet(sid, inst, params))
            roll = rng.random()
            if roll < 0.3:
                pkt[rng.randrange(len(pkt))] ^= 1 << rng.randrange(8)
            elif roll < 0.45:
                del pkt[rng.randrange(1, len(pkt)) :]
            elif roll < 0.55:
                pkt[5] = rng.randrange(256)
            elif roll < 0.65:
                pkt = bytearray(os.urandom(rng.randrange(1, 20))) + pkt
            burst += pkt
            sent += 1
        ser.write(bytes(burst))
        ser.read(ser.in_waiting)
    time.sleep(0.05)
    assert bus.running and bus.error is None
    port = connect(bus)
    for sid in (1, 2, 3):
        assert PH.ping(port, sid)[:2] == (1020, COMM_SUCCESS)
    st = bus.stats
    assert st.rx_packets > 500 and st.crc_errors > 100 and sent == 3000


def test_unplug_fails_the_host(make_bus, connect) -> None:
    bus = make_bus([1])
    port = connect(bus)
    assert PH.ping(port, 1)[1] == COMM_SUCCESS
    bus.unplug()
    assert bus.wait(1.0)
    with pytest.raises(serial.SerialException):
        port.writePort(raw_packet(1, 0x01))
        port.readPort(14)


def test_cli_serves_a_bus_until_sigint() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "dynamixel", "--ids", "1-3", "--mode", "lockstep"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert first.startswith("device: /dev/pts/"), first + proc.stderr.read()
        second = proc.stdout.readline()
        assert "3 servos" in second and "lockstep" in second
        port = PortHandler(first.split(": ", 1)[1].strip())
        assert port.openPort()
        assert PH.ping(port, 1)[:2] == (1020, COMM_SUCCESS)
        assert PH.ping(port, 4)[1] == COMM_RX_TIMEOUT
        port.closePort()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "packets received" in out


@pytest.mark.parametrize("ids", ["0-300", "5-2", "1,,2", "x", "1-3,2"])
def test_cli_rejects_bad_ids_with_one_line(ids: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "hil", "emulate", "dynamixel", "--ids", ids], cwd=ROOT,
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--ids" in proc.stderr


# --------------------------------------------------------------------------- answered in line

PING_1 = bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")


def _inline_bus(**kw) -> DynamixelBusEmulator:
    return DynamixelBusEmulator([ServoSpec(i) for i in (1, 2, 3)], mode="lockstep", **kw).start_inline()


def test_an_inline_bus_answers_the_sdk_in_the_hosts_thread() -> None:
    """`start_inline`: no server thread; the real SDK (through the bench's URL port handler) pings, writes and
    sync-reads the servos by the bus's `lockstep://` URL; every byte is executed before the write returns."""
    from drivers.dynamixel.port import UrlPortHandler

    threads = threading.active_count()
    bus = _inline_bus()
    port = UrlPortHandler(bus.inline_url)
    try:
        assert port.openPort() and not bus.running and threading.active_count() == threads
        assert [PH.ping(port, sid) for sid in (1, 2, 3)] == [(1020, COMM_SUCCESS, 0)] * 3
        assert PH.write1ByteTxRx(port, 2, TORQUE, 1) == (COMM_SUCCESS, 0)
        assert bus.wait_idle(0.0)  # nothing left to wait for
        assert PH.read1ByteTxRx(port, 2, TORQUE) == (1, COMM_SUCCESS, 0)
        assert bus.error is None
    finally:
        port.closePort()
        bus.stop()


def test_an_inline_bus_sends_a_late_reply_late_and_times_out_a_partial_packet() -> None:
    bus = _inline_bus(faults=DynamixelFaultPlan(delay_tx=1.0, delay_s=0.15))
    ser = serial.serial_for_url(bus.inline_url, 1_000_000, timeout=0.05)
    try:
        t0 = time.monotonic()
        ser.write(PING_1)
        assert ser.read(14) == b""  # not within 50 ms
        ser.timeout = 1.0
        assert len(ser.read(14)) == 14 and time.monotonic() - t0 >= 0.15
        with bus.lock:
            bus.faults.delay_tx = 0.0
        ser.write(PING_1[:5])  # half a packet, then silence: the parser drops it on its inter-byte timeout
        time.sleep(0.05)
        ser.write(PING_1)
        assert len(ser.read(14)) == 14
        assert bus.stats.timeouts == 1
    finally:
        ser.close()
        bus.stop()
