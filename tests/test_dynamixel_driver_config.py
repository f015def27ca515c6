"""The Dynamixel driver's pure parts: config validation, the control table and units, the URL PortHandler."""

from __future__ import annotations

import copy
import math
import time
from typing import Any

import pytest
from dynamixel_sdk import Protocol2PacketHandler
from dynamixel_sdk.robotis_def import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS

from drivers import ConfigError, DeviceDisconnected, available_drivers, make_driver
from drivers.dynamixel import DynamixelConfig, DynamixelDriver, UrlPortHandler
from drivers.dynamixel import control_table as ct
from drivers.dynamixel.driver import STATE_LENGTH, STATE_START
from drivers.dynamixel.port import Protocol2Handler
from hil.run.config_files import builtin_config, driver_entry, load_toml


@pytest.fixture
def entry() -> dict[str, Any]:
    path = builtin_config("dynamixel_5dof.toml")
    return copy.deepcopy(driver_entry(load_toml(path), path))


def _status(ph: Protocol2PacketHandler, dxl_id: int, error: int, params: bytes) -> bytes:
    body = [0xFF, 0xFF, 0xFD, 0x00, dxl_id, 0, 0, 0x55, error, *params]
    length = len(body) - 7 + 2
    body[5], body[6] = length & 0xFF, length >> 8
    crc = ph.updateCRC(0, body, len(body))
    return bytes([*body, crc & 0xFF, crc >> 8])


# --- the bench file -----------------------------------------------------------------------------
def test_bench_file_counts(entry: dict[str, Any]) -> None:
    config = DynamixelConfig.from_mapping(entry)
    assert config.ids == (1, 2, 3, 4, 5, 6)
    assert config.names == ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll", "gripper")
    base = config.joints[0].servo
    # -2.967 rad is 1934.2 counts below the centre: rounded inward
    assert (base.min_position, base.max_position) == (114, 3982)
    assert base.operating_mode == 3 and base.homing_offset_counts == 0
    assert base.velocity_limit == base.profile_velocity == round(1.0 / ct.VELOCITY_UNIT) == 42
    assert base.profile_acceleration == round(4.0 / ct.ACCELERATION_UNIT) == 11
    assert base.current_limit == round(2.0 / 2.69e-3) == 743
    gripper = config.gripper
    assert gripper is not None and gripper.servo.operating_mode == 5
    assert (gripper.open_counts, gripper.closed_counts) == (2048, 2048 + round(1.2 / ct.RAD_PER_COUNT))
    assert gripper.grasp_current_counts == round(0.3 / 2.69e-3) == 112
    assert gripper.servo.current_limit == 112  # defaults to the grasp current: the servo cannot squeeze harder
    assert config.watchdog_counts == 25 and config.return_delay_counts == 0
    assert config.fast_sync_read and config.retries == 2


def test_registry_builds_the_driver_without_touching_the_device(entry: dict[str, Any]) -> None:
    assert "dynamixel" in available_drivers()
    driver = make_driver(entry, "/dev/does-not-exist")
    assert isinstance(driver, DynamixelDriver)
    assert driver.joint_names == ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")
    assert driver.has_gripper
    assert driver.joints[0].resolution == pytest.approx(2 * math.pi / 4096)


def _set(entry: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    table: Any = entry
    for key in keys[:-1]:
        table = table[int(key)] if key.isdigit() else table[key]
    if value is _DELETE:
        del table[keys[-1]]
    else:
        table[keys[-1]] = value


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("baudrate", 12345, r"baudrate: expected a Dynamixel baud rate \(9600, 57600, .*\), got 12345$"),
        ("baudrate", 250_000, r"baudrate: expected a Dynamixel baud rate .*, got 250000$"),
        ("retries", -1, r"retries: expected a value >= 0, got -1$"),
        ("watchdog", 3.0, r"watchdog: expected a value <= 2.54, got 3.0$"),
        ("watchdog", 0.01, r"watchdog: expected 0 \(off\) or at least the Bus Watchdog's 0.02 s unit, got 0.01$"),
        ("return_delay", 0.001, r"return_delay: expected a value <= 0.000508, got 0.001$"),
        ("fast_sync_read", "yes", r"fast_sync_read: expected true or false, got 'yes'$"),
        ("latency_timer", -0.001, r"latency_timer: expected a value >= 0.0, got -0.001$"),
        ("baud", 1, r"baud: expected one of baudrate, driver, .*, got unknown key 'baud'$"),
        ("joints", [], r"joints: expected a non-empty list, got \[\]$"),
        ("joints.0.id", _DELETE, r"joints\[0\]\.id: expected a value \(the key is required\), got nothing$"),
        ("joints.0.id", 253, r"joints\[0\]\.id: expected a value <= 252, got 253$"),
        ("joints.0.id", True, r"joints\[0\]\.id: expected an integer, got True$"),
        ("joints.1.id", 1, r"joints\[1\]\.id: expected an ID no other servo on the bus has, got 1$"),
        ("gripper.id", 3, r"gripper\.id: expected an ID no other servo on the bus has, got 3$"),
        ("joints.0.model", "XL430-W250", r"joints\[0\]\.model: expected a servo this driver knows \(XM430-W350\), "
                                         r"got 'XL430-W250'$"),
        ("joints.0.model", _DELETE, r"joints\[0\]\.model: expected a value \(the key is required\), got nothing$"),
        ("joints.0.lower", 3.0, r"joints\[0\]\.lower: expected a value below upper \(2.967\), got 3.0$"),
        ("joints.0.lower", -3.2, r"joints\[0\]\.lower: expected a limit within one servo turn .*position mode covers "
                                 r"0..4095 .*servo position -38\), got -3.2$"),
        ("joints.0.lower", math.nan, r"joints\[0\]\.lower: expected a finite number, got nan$"),
        ("joints.0.lower", 0.5, r"joints\[0\]\.lower: expected limits with joint zero between them, got 0.5$"),
        ("joints.0.gear_ratio", 0, r"joints\[0\]\.gear_ratio: expected a positive gear ratio, got 0$"),
        ("joints.0.gear_ratio", "two", r"joints\[0\]\.gear_ratio: expected a positive number or \[num, den\], "
                                       r"got 'two'$"),
        ("joints.0.gear_ratio", [3, 0], r"joints\[0\]\.gear_ratio: expected a positive number or \[num, den\], "
                                        r"got \[3, 0\]$"),
        ("joints.0.gear_ratio", [3, 1], r"joints\[0\]\.lower: expected a limit within one servo turn through "
                                        r"gear_ratio 3 "),
        ("joints.0.homing_offset", 2.0, r"joints\[0\]\.homing_offset: expected an offset within \+-1.5708 rad .*"
                                        r"this is 1304\), got 2.0$"),
        ("joints.0.max_velocity", 0.001, r"joints\[0\]\.max_velocity: expected 1..1023 counts of 0.229 rpm .*"
                                         r"this is 0\), got 0.001$"),
        ("joints.0.max_velocity", 30.0, r"joints\[0\]\.max_velocity: expected 1..1023 counts .*this is 1251\), "
                                        r"got 30.0$"),
        ("joints.0.max_acceleration", 0.0, r"joints\[0\]\.max_acceleration: expected 1..32767 counts of "
                                           r"214.577 rpm\^2 .*this is 0\), got 0.0$"),
        ("joints.0.current_limit", 5.0, r"joints\[0\]\.current_limit: expected 1..1193 counts of 2.69 mA "
                                        r"\(at most 3.209 A; this is 1859\), got 5.0$"),
        ("joints.0.invert_dir", 1, r"joints\[0\]\.invert_dir: expected true or false, got 1$"),
        ("joints.0.gear", 2, r"joints\[0\]\.gear: expected one of .*gear_ratio.*, got unknown key 'gear'$"),
        ("joints.1.name", "base", r"joints\[1\]\.name: expected a name no other joint has, got 'base'$"),
        ("joints.1.name", "gripper", r"joints\[1\]\.name: expected a name other than 'gripper' \(there is a "
                                     r"gripper\), got 'gripper'$"),
        ("gripper.closed", 0.0, r"gripper\.closed: expected a value at least one count \(0.00153398 rad\) from open "
                                r"\(0.0\), got 0.0$"),
        ("gripper.closed", 4.0, r"gripper\.closed: expected an angle within \+-pi of the centre .*servo position "
                                r"4656\), got 4.0$"),
        ("gripper.grasp_current", _DELETE, r"gripper\.grasp_current: expected a value \(the key is required\), "
                                           r"got nothing$"),
        ("gripper.current_limit", 0.2, r"gripper\.grasp_current: expected a current <= current_limit \(0.2 A\), "
                                       r"got 0.3$"),
        ("gripper.squeeze", 1.0, r"gripper\.squeeze: expected one of closed, .*, got unknown key 'squeeze'$"),
        ("gripper", "yes", r"gripper: expected a table, got 'yes'$"),
    ],
)
def test_bad_config_is_one_line_naming_the_key(entry: dict[str, Any], path: str, value: Any, message: str) -> None:
    _set(entry, path, value)
    with pytest.raises(ConfigError, match=message) as info:
        DynamixelConfig.from_mapping(entry, "bench.toml [driver]")
    assert "\n" not in str(info.value)
    assert str(info.value).startswith("bench.toml [driver]: ")


def test_optional_keys_default(entry: dict[str, Any]) -> None:
    for key in ("retries", "watchdog", "return_delay", "fast_sync_read", "baudrate"):
        del entry[key]
    for key in ("gear_ratio", "invert_dir", "homing_offset", "max_velocity", "max_acceleration", "current_limit"):
        del entry["joints"][0][key]
    config = DynamixelConfig.from_mapping(entry)
    joint = config.joints[0]
    assert joint.gear == 1 and not joint.invert_dir and joint.servo.current_limit == 1193
    assert config.baudrate == 1_000_000 and config.watchdog == 0.5 and config.latency_timer == 0.016


# --- joint and gripper mapping ------------------------------------------------------------------
def test_joint_angle_mapping_follows_the_formula(entry: dict[str, Any]) -> None:
    entry["joints"][1].update(gear_ratio=[3, 1], invert_dir=True, lower=-0.9, upper=0.9)
    config = DynamixelConfig.from_mapping(entry)
    plain, geared = config.joints[0], config.joints[1]
    assert plain.to_counts(0.0) == 2048 and plain.to_angle(2048) == 0.0
    # q = sign * (counts - 2048) * 2 pi / 4096 / gear
    assert geared.to_counts(0.1) == 2048 - round(0.1 * 3 / ct.RAD_PER_COUNT)
    assert geared.to_angle(2048 - 300) == pytest.approx(300 * 2 * math.pi / 4096 / 3)
    for q in (-0.9, -0.3, 0.0, 0.25, 0.9):
        assert abs(geared.to_angle(geared.to_counts(q)) - q) <= geared.rad_per_count / 2 + 1e-12
    # position limits: inside [lower, upper] after inversion, and goals never leave them
    low, high = geared.servo.min_position, geared.servo.max_position
    assert geared.lower <= geared.to_angle(high) and geared.to_angle(low) <= geared.upper
    assert geared.to_counts(0.9 + 1e-9) in (low, high) and geared.to_counts(-0.9) in (low, high)


def test_gripper_closure_maps_onto_whole_counts(entry: dict[str, Any]) -> None:
    gripper = DynamixelConfig.from_mapping(entry).gripper
    assert gripper is not None
    assert gripper.target_counts(0.0) == gripper.open_counts
    assert gripper.target_counts(1.0) == gripper.closed_counts
    assert gripper.closure(gripper.open_counts) == 0.0 and gripper.closure(gripper.closed_counts) == 1.0
    mid = gripper.target_counts(0.5)
    assert gripper.closure(mid) == pytest.approx(0.5, abs=1 / (gripper.closed_counts - gripper.open_counts))
    assert gripper.closure(gripper.closed_counts + 5) == 1.0 and gripper.closure(gripper.open_counts - 5) == 0.0
    entry["gripper"].update(open=1.2, closed=0.0)  # a jaw that closes toward lower counts
    reverse = DynamixelConfig.from_mapping(entry).gripper
    assert reverse is not None and reverse.target_counts(1.0) == 2048 and reverse.closure(2048) == 1.0


# --- control table and units --------------------------------------------------------------------
def test_units_are_the_e_manuals() -> None:
    assert math.isclose(ct.VELOCITY_UNIT, 0.229 * 2 * math.pi / 60)  # 0.02398 rad/s
    assert math.isclose(ct.ACCELERATION_UNIT, 214.577 * 2 * math.pi / 3600)  # 0.3745 rad/s^2
    assert math.isclose(ct.RAD_PER_COUNT, math.radians(0.087890625))
    assert ct.CURRENT_UNIT == 2.69e-3 and ct.WATCHDOG_UNIT == 0.02 and ct.RETURN_DELAY_UNIT == 2e-6
    assert ct.velocity_counts(1.0) == 42 and ct.acceleration_counts(4.0) == 11 and ct.current_counts(0.3) == 112
    assert ct.watchdog_counts(0.5) == 25 and ct.watchdog_counts(0.021) == 2 and ct.watchdog_counts(0.0) == 0
    assert ct.return_delay_counts(0.0005) == 250
    assert ct.position_counts(0.0) == 2048 and ct.position_counts(math.pi / 2) == 3072


def test_items_encode_two_complement_and_decode_back() -> None:
    offset = ct.XM430_ITEMS["Homing Offset"]
    assert offset.encode(-5) == [0xFB, 0xFF, 0xFF, 0xFF] and offset.decode(bytes([0xFB, 0xFF, 0xFF, 0xFF])) == -5
    watchdog = ct.XM430_ITEMS["Bus Watchdog"]
    assert watchdog.decode([0xFF]) == -1  # the watchdog-tripped state
    assert ct.XM430_ITEMS["Model Number"].decode([0xFC, 0x03]) == 1020


def test_state_block_is_contiguous_and_ends_at_present_position() -> None:
    t = ct.XM430_ITEMS
    names = ["Realtime Tick", "Moving", "Moving Status", "Present PWM", "Present Current", "Present Velocity",
             "Present Position"]
    address = STATE_START
    for name in names:
        assert t[name].address == address, name
        address += t[name].size
    assert address == STATE_START + STATE_LENGTH == 136
    assert (t["Hardware Error Status"].address, t["Goal Position"].address, t["Bus Watchdog"].address) == (70, 116, 98)


def test_control_table_agrees_with_the_emulators_transcription() -> None:
    """Two transcriptions of the e-manual (ours, the emulator's) must agree item by item."""
    emulated = pytest.importorskip("sim_backends.dynamixel.control_table")
    theirs = {item.name: item for item in emulated.XM430_W350}
    for name, ours in ct.XM430_ITEMS.items():
        other = theirs.get(name)
        assert other is not None, name
        assert (ours.address, ours.size, ours.access, ours.area, ours.signed) == (
            other.address, other.size, other.access, other.area, other.signed), name
    assert ct.XM430_W350.number == emulated.MODEL_NUMBER


def test_fault_and_status_names() -> None:
    assert ct.hardware_error_names(0x21) == ("input_voltage", "overload")
    assert ct.hardware_error_names(0x3D) == ("input_voltage", "overheating", "motor_encoder", "electrical_shock",
                                             "overload")
    assert ct.SHUTDOWN_ALL == 0x3D
    assert [ct.status_error_name(code) for code in range(1, 8)] == [
        "result_fail", "instruction", "crc", "data_range", "data_length", "data_limit", "access"]
    assert ct.status_error_name(0x80 | 7) == "access"  # the Alert bit is not part of the number
    assert ct.model_name(1020) == "1020 (XM430-W350)" and ct.model_name(4242) == "4242"


# --- the URL PortHandler ------------------------------------------------------------------------
def test_url_port_handler_runs_the_sdk_over_loop() -> None:
    port = UrlPortHandler("loop://", latency_timer_ms=1.0)
    port.baudrate = 4_500_000  # not in the SDK's own table: a URL has no baud-rate table
    assert port.openPort()
    ph = Protocol2PacketHandler()
    try:
        status = _status(ph, 3, 0x80, bytes([0xFC, 0x03, 46]))
        port.writePort(status)
        port.setPacketTimeout(14)
        rx, result = ph.rxPacket(port, False)
        assert result == COMM_SUCCESS and rx[4] == 3 and rx[8] == 0x80 and rx[9:12] == [0xFC, 0x03, 46]
        port.writePort(status[:9])  # half a packet: corrupt once the deadline passes
        port.setPacketTimeout(14)
        _rx, result = ph.rxPacket(port, False)
        assert result == COMM_RX_CORRUPT
        port.setPacketTimeout(14)
        start = time.monotonic()
        _rx, result = ph.rxPacket(port, False)
        assert result == COMM_RX_TIMEOUT
        assert time.monotonic() - start < 0.05  # 2 x 1 ms latency + 2 ms margin, not the SDK's 34 ms
        assert port.is_using is False
    finally:
        port.closePort()
    assert not port.is_open


def test_reply_deadline_is_the_sdk_formula_with_our_latency_timer() -> None:
    port = UrlPortHandler("loop://")
    port.openPort()
    try:
        port.setPacketTimeout(11)
        assert port.packet_timeout == pytest.approx(11 * 0.01 + 2 * 16.0 + 2.0)  # the SDK's 34 ms at 1 Mbps
        port.latency_timer_ms = 1.0
        port.setPacketTimeout(100)
        assert port.packet_timeout == pytest.approx(100 * 0.01 + 2.0 + 2.0)
        port.broadcast_timeout_ms = 50.0
        port.setPacketTimeoutMillis(807.0)
        assert port.packet_timeout == 50.0
    finally:
        port.closePort()


def test_hard_deadline_stops_a_babbling_line() -> None:
    port = UrlPortHandler("loop://", latency_timer_ms=0.0, margin_ms=0.5)
    port.openPort()
    try:
        port.setPacketTimeout(1)
        time.sleep(0.01)
        port.writePort(b"\x00" * 64)
        assert port.readPort(64) == b""  # past twice the deadline: nothing more is taken
    finally:
        port.closePort()


def test_missing_device_is_disconnected_naming_it() -> None:
    port = UrlPortHandler("/dev/ttyDOES-NOT-EXIST")
    with pytest.raises(DeviceDisconnected, match="/dev/ttyDOES-NOT-EXIST: cannot open serial port"):
        port.openPort()


# --- the packet handler -------------------------------------------------------------------------
def test_packet_handler_crc_is_the_sdks() -> None:
    import random

    sdk, ours = Protocol2PacketHandler(), Protocol2Handler()
    rng = random.Random(4)
    for n in (0, 1, 7, 64, 300, 1024):
        data = [rng.randrange(256) for _ in range(n)]
        for init in (0, 0x1D15, 0xFFFF):
            assert ours.updateCRC(init, data, n) == sdk.updateCRC(init, data, n)
    ping = [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]
    assert ours.updateCRC(0, ping, 8) == 0x4E19  # the e-manual's PING of ID 1: ... 19 4E
    assert ours.updateCRC(0, list(b"123456789"), 9) == 0xFEE8  # CRC-16/BUYPASS check value


def test_packet_handler_stuffs_what_it_sends() -> None:
    ours, sdk = Protocol2Handler(), Protocol2PacketHandler()
    plain = [0xFF, 0xFF, 0xFD, 0x00, 1, 8, 0, 0x03, 100, 0, 1, 2, 3, 0, 0]
    assert ours.addStuffing(list(plain)) == plain  # nothing to stuff: unchanged
    packet = [0xFF, 0xFF, 0xFD, 0x00, 1, 8, 0, 0x03, 100, 0, 0xFF, 0xFF, 0xFD, 0, 0]
    sent = list(packet)
    sdk.addStuffing(sent)
    assert sent == packet  # the SDK computes the stuffed packet and drops it (FACTS.md)
    ours.addStuffing(packet)
    assert packet == [0xFF, 0xFF, 0xFD, 0x00, 1, 9, 0, 0x03, 100, 0, 0xFF, 0xFF, 0xFD, 0xFD, 0, 0]
    assert ours.removeStuffing(list(packet))[5] == 8  # and the SDK's own receive undoes it
