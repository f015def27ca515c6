"""The CAN arm driver (drivers/can_arm/): its pure parts, then against the emulated CiA 402 drives.

The pure parts: the [driver] table's schema and conversions, the device strings, the EMCY names, the
interpolation period. Against the emulated drives (sim_backends/can_drive/, on python-can's virtual
bus, reached through `hil.emulated.arm.emulated_arm` in lockstep): the lifecycle, motion within one
increment, `planned`, limits, both kinds of gripper, every fault of profile section 6 as the named
error within a bounded number of periods, a missing node at open, frames that are not ours.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from fractions import Fraction
from typing import Any

import can
import numpy as np
import pytest

from drivers import (
    ConfigError,
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    DriverError,
    Lifecycle,
    ProtocolError,
    TargetOutOfLimits,
    available_drivers,
    make_driver,
)
from drivers.can_arm import CanArmConfig, CanArmDriver, parse_device
from drivers.can_arm.profile import (
    FOLLOWING_ERROR,
    HOST_HEARTBEAT_LOST,
    OVER_CURRENT,
    OVER_TEMPERATURE,
    OVER_VOLTAGE,
    emcy_name,
    fault_text,
    interpolation_period,
    state_of,
)
from drivers.can_arm.units import Scale
from hil.emulated.arm import default_driver_entry, emulated_arm
from tests.can_arm_bench import can_entry

TS = 0.02


# --- the [driver] table ----------------------------------------------------------------------------------
def test_the_test_bench_converts_to_increments() -> None:
    config = CanArmConfig.from_mapping(can_entry())
    assert config.node_ids == (1, 2, 3, 4, 5, 6)
    assert config.names == ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll", "gripper")
    base, shoulder = config.joints[0], config.joints[1]
    assert base.scale.gear == 50 and shoulder.scale.gear == Fraction(160, 3)
    assert base.resolution == pytest.approx(2 * math.pi / (131072 * 50))
    # limits rounded inward, through the direction
    per_rad = 131072 * 50 / (2 * math.pi)
    assert base.position_limits == (math.ceil(-2.967 * per_rad), math.floor(2.967 * per_rad))
    low, high = shoulder.position_limits
    assert low == -high and shoulder.scale.angle(high) < 0 and shoulder.scale.angle(high) >= -1.571
    assert base.velocity_increments == math.floor(1.0 * per_rad)
    assert base.acceleration_increments == math.floor(4.0 * per_rad)
    assert base.following_window == round(0.05 * per_rad)
    gripper = config.gripper
    assert gripper is not None and gripper.kind == "drive"
    assert (gripper.open_increments, gripper.closed_increments) == (0, round(1.2 * 4096 / (2 * math.pi)))
    assert gripper.target_increments(0.0) == 0 and gripper.target_increments(1.0) == gripper.closed_increments
    assert gripper.closure(gripper.closed_increments) == 1.0 and gripper.closure(-5) == 0.0
    assert (config.heartbeat_ms, config.heartbeat_timeout_ms, config.host_timeout_ms) == (100, 350, 500)
    output = CanArmConfig.from_mapping(can_entry("digital_output"))
    assert output.gripper is not None and output.gripper.kind == "digital_output"
    assert output.node_ids == (1, 2, 3, 4, 5)  # the jaw is on wrist_roll's drive: no sixth drive


def test_the_bench_file_builds_the_driver_without_touching_the_bus() -> None:
    assert "can_arm" in available_drivers()
    entry = default_driver_entry("can_5dof.toml")
    driver = make_driver(entry, "virtual:nobody-here")
    assert isinstance(driver, CanArmDriver) and driver.state is Lifecycle.UNCONFIGURED
    assert driver.joint_names == ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll") and driver.has_gripper
    for joint, table in zip(driver.joints, entry["joints"], strict=True):
        assert (joint.lower, joint.upper, joint.max_velocity) == (table["lower"], table["upper"],
                                                                   table["max_velocity"])
        assert joint.resolution == pytest.approx(2 * math.pi / (table["counts_per_rev"] * table["gear_ratio"]))
        assert joint.min_velocity == 0.0  # a CSP drive has no start rate
        assert joint.slowest_speed(TS) == joint.resolution / TS  # one increment per period
    assert make_driver(entry, "[driver]").joints == driver.joints  # a bench file is checked with no device


def test_units_round_trip_and_direction() -> None:
    scale = Scale(4096, Fraction(160, 3), invert_dir=True)
    for angle in (0.0, 0.3, -1.2, 1.571):
        increments = scale.increments(angle)
        assert abs(scale.angle(increments) - angle) <= scale.rad_per_increment / 2 + 1e-15
        assert increments == 0 or (increments > 0) == (angle < 0)  # inverted
    assert scale.limits(-1.0, 1.0) == (-scale.limits(-1.0, 1.0)[1], scale.limits(-1.0, 1.0)[1])


def _set(entry: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    table: Any = entry
    for key in path[:-1]:
        table = table[key]
    if value is _DELETE:
        del table[path[-1]]
    else:
        table[path[-1]] = value
    return entry


_DELETE = object()

BAD_LINES = [
    (("joints", 1, "node_id"), 127, "joints[1].node_id: expected a node ID 1..126 (127 is the host's own heartbeat)"),
    (("joints", 1, "node_id"), 1, "joints[1].node_id: expected a node ID no other drive on the bus has, got 1"),
    (("gripper", "node_id"), 3, "gripper.node_id: expected a node ID no other drive on the bus has, got 3"),
    (("joints", 0, "node_id"), 0, "joints[0].node_id: expected a value >= 1, got 0"),
    (("joints", 0, "node_id"), "1", "joints[0].node_id: expected an integer, got '1'"),
    (("joints", 2, "name"), "base", "joints[2].name: expected a name no other joint has, got 'base'"),
    (("joints", 2, "name"), "gripper", "joints[2].name: expected a name other than 'gripper'"),
    (("joints", 0, "lower"), 3.0, "joints[0].lower: expected a value below upper (2.967), got 3.0"),
    (("joints", 0, "max_velocity"), 0.0, "joints[0].max_velocity: expected a value > 0.0, got 0.0"),
    (("joints", 0, "max_velocity"), 1e-9, "joints[0].max_velocity: expected a value that is 1..4294967295 "
                                          "increments/s in 0x607F (this is 0)"),
    (("joints", 0, "following_error"), 1e-8, "joints[0].following_error: expected a value that is 1..4294967295"),
    (("joints", 0, "gear_ratio"), [1, 0], "joints[0].gear_ratio: expected a positive number or [num, den]"),
    (("joints", 0, "counts_per_rev"), _DELETE, "joints[0].counts_per_rev: expected a value (the key is required)"),
    (("joints", 0, "colour"), "red", "joints[0].colour: expected one of counts_per_rev, following_error, gear_ratio, "
                                     "invert_dir, lower, max_acceleration, max_velocity, name, node_id, upper, "
                                     "got unknown key 'colour'"),
    (("joints",), [], "joints: expected a non-empty list"),
    (("gripper", "kind"), "claw", 'gripper.kind: expected "drive" or "digital_output", got \'claw\''),
    (("gripper", "kind"), _DELETE, 'gripper.kind: expected "drive" or "digital_output", got None'),
    (("gripper",), 3, "gripper: expected a table, got 3"),
    (("gripper", "closed"), 0.0001, "gripper.closed: expected a value at least one increment"),
    (("gripper", "joint"), "elbow", "gripper.joint: expected one of closed, counts_per_rev, gear_ratio, kind, "
                                    "max_acceleration, max_velocity, node_id, open, got unknown key 'joint'"),
    (("bitrate",), 300000, "bitrate: expected a CiA 301 bit rate (10000, 20000"),
    (("heartbeat_timeout_ms",), 100, "heartbeat_timeout_ms: expected a timeout longer than heartbeat_ms (100), "
                                     "got 100"),
    (("host_timeout_ms",), 50, "host_timeout_ms: expected 0 (off) or a timeout longer than heartbeat_ms (100), "
                               "got 50"),
    (("heartbeat_ms",), 70000, "heartbeat_ms: expected a value <= 65535, got 70000"),
    (("pdo_timeout",), 0.0, "pdo_timeout: expected a value > 0.0, got 0.0"),
    (("state_timeout",), True, "state_timeout: expected a number, got True"),
]


@pytest.mark.parametrize(("path", "value", "expected"), BAD_LINES)
def test_a_bad_config_value_is_one_line_naming_the_key(path: tuple[Any, ...], value: Any, expected: str) -> None:
    entry = _set(can_entry(), path, value)
    with pytest.raises(ConfigError) as err:
        make_driver(entry, "virtual:x")
    message = str(err.value)
    assert "\n" not in message and message.startswith("can_arm driver for virtual:x: "), message
    assert expected in message, message


def test_bad_digital_output_gripper_lines() -> None:
    entry = can_entry("digital_output")
    entry["gripper"]["joint"] = "knee"
    with pytest.raises(ConfigError, match=r"gripper\.joint: expected the name of a joint \(base, shoulder, elbow, "
                                          r"wrist_pitch, wrist_roll\), got 'knee'"):
        make_driver(entry, "virtual:x")
    entry = can_entry("digital_output")
    entry["gripper"]["node_id"] = 6
    with pytest.raises(ConfigError, match=r"gripper\.node_id: expected one of close_time, joint, kind, got unknown key "
                                          r"'node_id'"):
        make_driver(entry, "virtual:x")
    entry = can_entry("digital_output")
    entry["gripper"]["close_time"] = -1.0
    with pytest.raises(ConfigError, match=r"gripper\.close_time: expected a value > 0\.0, got -1\.0"):
        make_driver(entry, "virtual:x")
    entry = can_entry(None)
    entry["heartbeat_ms"] = 0
    with pytest.raises(ConfigError, match=r"host_timeout_ms: expected 0 \(off\): with heartbeat_ms = 0"):
        make_driver(entry, "virtual:x")
    entry["host_timeout_ms"] = 0
    assert CanArmConfig.from_mapping(entry).heartbeat_ms == 0  # no heartbeats at all is allowed


# --- device strings ------------------------------------------------------------------------------------
GOOD_DEVICES = [
    ("virtual:bench", {"interface": "virtual", "channel": "bench", "receive_own_messages": False}),
    ("socketcan:can0", {"interface": "socketcan", "channel": "can0", "receive_own_messages": False}),
    ("pcan:PCAN_USBBUS1", {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 500000}),
    ("slcan:/dev/ttyACM0", {"interface": "slcan", "channel": "/dev/ttyACM0", "bitrate": 500000}),
    ("slcan:/dev/ttyUSB0@115200", {"interface": "slcan", "channel": "/dev/ttyUSB0@115200", "bitrate": 500000}),
    ("kvaser:0", {"interface": "kvaser", "channel": 0, "bitrate": 500000}),
    ("socketcand:127.0.0.1:29536/can0",
     {"interface": "socketcand", "channel": "can0", "host": "127.0.0.1", "port": 29536, "tcp_tune": True}),
    ("socketcand:[::1]:29536/vcan1",
     {"interface": "socketcand", "channel": "vcan1", "host": "::1", "port": 29536, "tcp_tune": True}),
    ("socketcand:bench-pi.local:29536/can1",
     {"interface": "socketcand", "channel": "can1", "host": "bench-pi.local", "port": 29536, "tcp_tune": True}),
]


@pytest.mark.parametrize(("device", "kwargs"), GOOD_DEVICES)
def test_device_strings_become_python_can_arguments(device: str, kwargs: dict[str, Any]) -> None:
    assert parse_device(device).bus_kwargs(500000) == kwargs


BAD_DEVICES = [
    ("can0", "not a CAN device: expected <interface>:<channel>"),
    ("/dev/ttyUSB0", "not a CAN device"),
    ("serial:/dev/ttyUSB0", "not a CAN device"),
    ("virtual:", "virtual: expected a channel after 'virtual:'"),
    ("socketcan: can0", "expected a channel after 'socketcan:' without spaces"),
    ("socketcan:averyveryverylongname", "socketcan: expected a network interface name"),
    ("pcan:USB1", "pcan: expected a PCAN channel such as PCAN_USBBUS1, got 'USB1'"),
    ("kvaser:first", "kvaser: expected a channel number such as 0, got 'first'"),
    ("socketcand:127.0.0.1/can0", "socketcand: expected HOST:PORT/CHANNEL"),
    ("socketcand:127.0.0.1:29536", "socketcand: expected HOST:PORT/CHANNEL"),
    ("socketcand:127.0.0.1:70000/can0", "socketcand: expected a TCP port 1..65535, got 70000"),
]


@pytest.mark.parametrize(("device", "expected"), BAD_DEVICES)
def test_a_bad_device_string_is_refused_at_open_in_one_line(device: str, expected: str) -> None:
    with pytest.raises(ConfigError) as parsed:
        parse_device(device)
    assert expected in str(parsed.value) and parsed.value.device == device and "\n" not in str(parsed.value)
    driver = make_driver(can_entry(), device)  # building it touches nothing ...
    with pytest.raises(ConfigError) as err:  # ... opening it is refused, naming the device
        driver.open()
    assert err.value.device == device and expected in str(err.value)
    assert driver.state is Lifecycle.ERROR
    driver.emergency_stop()  # never raises, with no bus either
    driver.close()


def test_an_interface_that_cannot_open_is_a_named_error() -> None:
    driver = make_driver(can_entry(), "socketcan:nosuchcan9")
    with pytest.raises(DriverError) as err:
        driver.open()
    assert isinstance(err.value, DeviceDisconnected | ConfigError) and "socketcan:nosuchcan9" in str(err.value)
    driver.close()


# --- profile pieces ------------------------------------------------------------------------------------
def test_emcy_codes_are_named_as_section_6_says() -> None:
    assert fault_text(FOLLOWING_ERROR, "elbow", 3) == "following error on elbow (node 3)"
    assert fault_text(OVER_CURRENT, "base", 1) == "over-current on base (node 1)"
    assert fault_text(OVER_VOLTAGE, "base", 1) == "over-voltage on base (node 1)"
    assert fault_text(OVER_TEMPERATURE, "gripper", 6) == "over-temperature on gripper (node 6)"
    assert fault_text(HOST_HEARTBEAT_LOST, "elbow", 3) == "node 3 (elbow) lost the host's heartbeat"
    assert emcy_name(0x2100) == "current error 0x2100"  # others by their CiA 301 class
    assert emcy_name(0x8100) == "monitoring error 0x8100"
    assert emcy_name(0x4210) == "temperature error 0x4210"
    assert emcy_name(0xFF01) == "device specific error 0xFF01"


def test_statusword_states_and_the_interpolation_period() -> None:
    assert state_of(0x0240) == "SWITCH ON DISABLED"
    assert state_of(0x1637) == "OPERATION ENABLED"  # with voltage, remote, target reached, CSP follows
    assert state_of(0x0208) == "FAULT" and state_of(0x020F) == "FAULT REACTION ACTIVE"
    assert interpolation_period(0.02) == (20, -3)
    assert interpolation_period(0.0025) == (25, -4)
    assert interpolation_period(1.0) == (100, -2)


# --- against the emulated drives ------------------------------------------------------------------------
@pytest.fixture
def bench() -> Iterator[tuple[Any, CanArmDriver]]:
    with emulated_arm(can_entry(), mode="lockstep", period_s=TS, enable=True) as (arm, driver):
        assert isinstance(driver, CanArmDriver)
        yield arm, driver


def _resolution(driver: CanArmDriver) -> np.ndarray:
    return np.array([j.resolution for j in driver.joints])


def _go(driver: CanArmDriver, goal: np.ndarray, periods: int = 200, gripper: float | None = None) -> list[Any]:
    states = []
    for k in range(periods):
        driver.write(goal, TS, gripper=gripper if k == 0 else None)
        state = driver.read()
        states.append(state)
        if np.all(np.abs(state.positions - goal) <= _resolution(driver)) and not state.velocities.any():
            break
    return states


def test_lifecycle_to_active_and_back(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    assert driver.state is Lifecycle.ACTIVE
    info = driver.describe()
    assert info["interface"] == "virtual" and [d["node_id"] for d in info["drives"]] == [1, 2, 3, 4, 5, 6]
    assert all("vendor_id" in d for d in info["drives"])
    driver.disable()
    assert driver.state is Lifecycle.INACTIVE
    assert all(arm.drive(name).state == "READY TO SWITCH ON" for name in (*driver.joint_names, "gripper"))
    driver.enable()
    assert all(arm.drive(name).state == "OPERATION ENABLED" for name in (*driver.joint_names, "gripper"))
    driver.stop()
    assert driver.state is Lifecycle.INACTIVE
    assert all(arm.drive(name).state == "SWITCH ON DISABLED" for name in driver.joint_names)
    assert arm.drive("gripper").state == "OPERATION ENABLED"  # the gripper keeps holding
    driver.enable()
    assert driver.state is Lifecycle.ACTIVE
    counters = driver.counters
    assert counters.syncs > 0 and counters.tpdos == 2 * 6 * counters.syncs and counters.rpdos > 0
    assert counters.heartbeats > 0 and counters.missed_tpdos == 0 and counters.ignored_frames == 0


def test_joints_reach_targets_within_one_increment(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    res = _resolution(driver)
    q0 = driver.read().positions
    goal = q0 + np.array([0.2, -0.15, 0.1, 0.25, -0.3])  # inverted joints (shoulder, wrist_pitch) among them
    states = _go(driver, goal)
    final = states[-1]
    np.testing.assert_array_less(np.abs(final.positions - goal), res + 1e-12)
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - goal), res + 1e-12)
    np.testing.assert_array_less(np.abs(final.residual), res / 2 + 1e-12)
    assert not final.velocities.any() and np.array_equal(final.planned, final.positions)
    speeds = np.abs(np.array([s.velocities for s in states]))
    assert np.all(speeds <= np.array([j.max_velocity for j in driver.joints]) + res / TS)
    stamps = np.array([s.stamp for s in states])
    np.testing.assert_allclose(np.diff(stamps), TS)  # the bus time: one period per SYNC


def test_planned_is_the_target_the_drives_accepted(bench: tuple[Any, CanArmDriver]) -> None:
    """In CSP a target is accepted at the SYNC after its RPDO: after that read, `planned` is the target (where
    the interpolation ends), `positions` where the motors are; at rest they agree."""
    _arm, driver = bench
    res = _resolution(driver)
    q0 = driver.read().positions
    goal = q0 + 0.3
    driver.write(goal, TS)
    state = driver.read()
    np.testing.assert_array_less(np.abs(state.planned - goal), res / 2 + 1e-12)  # the target, on the grid
    assert np.all(np.abs(state.positions - q0) < 0.3 / 2)  # still far from it
    driver.write(goal + 0.01, TS)  # a newer target, not yet accepted (no SYNC yet): planned unchanged
    np.testing.assert_array_equal(driver._joint_state().planned, state.planned)
    driver.read()
    np.testing.assert_array_less(np.abs(driver.read().planned - goal - 0.01), res / 2 + 1e-12)
    final = _go(driver, goal + 0.01)[-1]
    np.testing.assert_array_equal(final.planned, final.positions)


def test_targets_outside_the_limits_are_refused_and_nothing_is_sent(bench: tuple[Any, CanArmDriver]) -> None:
    _arm, driver = bench
    q = driver.read().positions
    rpdos = driver.counters.rpdos
    for i, joint in enumerate(driver.joints):
        target = q.copy()
        target[i] = joint.upper + 0.01
        with pytest.raises(TargetOutOfLimits, match=rf"joint {joint.name} outside"):
            driver.write(target, TS)
    assert driver.counters.rpdos == rpdos and driver.state is Lifecycle.ACTIVE
    # the limits themselves are allowed: the drive's 0x607D is inside them, the target clamped to it
    upper = np.array([j.upper for j in driver.joints])
    driver.write(upper, TS)
    state = driver.read()
    assert not any(f.startswith("internal limit") for f in state.flags)
    limits = np.array([driver.config.joints[i].position_limits for i in range(5)])
    sign = np.array([j.scale.sign for j in driver.config.joints])
    expected = driver._scales.angles(np.where(sign > 0, limits[:, 1], limits[:, 0]))
    np.testing.assert_allclose(state.planned, expected)
    assert np.all(np.abs(state.planned - upper) <= _resolution(driver))


def test_the_gripper_drive_opens_and_closes(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    q = driver.read().positions
    assert driver.read().gripper == pytest.approx(0.0, abs=1e-3) and arm.true_gripper_closure() == 0.0
    for closure in (1.0, 0.0, 0.5):
        for k in range(40):
            driver.write(q, TS, gripper=closure if k == 0 else None)
            state = driver.read()
            if abs(arm.true_gripper_closure() - closure) < 1e-3 and state.gripper == pytest.approx(closure, abs=1e-3):
                break
        assert arm.true_gripper_closure() == pytest.approx(closure, abs=1e-3), closure
        assert state.gripper == pytest.approx(closure, abs=1e-3)
        # 1.2 rad at 6 rad/s: 0.2 s plus the ramp and the one period the target is loaded before its edge
        assert k <= 20, k
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - q), _resolution(driver) + 1e-12)


def test_the_digital_output_gripper_switches_by_sdo_and_reads_its_sensors() -> None:
    with emulated_arm(can_entry("digital_output"), mode="lockstep", period_s=TS) as (arm, driver):
        assert driver.has_gripper and driver.read().gripper == 0.0  # the open sensor
        q = driver.read().positions
        seen = []
        for k in range(40):
            driver.write(q, TS, gripper=1.0 if k == 0 else None)
            seen.append(driver.read().gripper)
            if seen[-1] == 1.0:
                break
        assert seen[-1] == 1.0 and 0.5 in seen  # between the sensors while it moves
        assert arm.drive("wrist_roll").value(0x60FE, 1) & (1 << 16)
        assert arm.true_gripper_closure() == 1.0 and k <= 0.4 / TS + 2
        sdos = driver.counters.sdos
        for _ in range(5):  # an unchanged target sends no SDO
            driver.write(q, TS, gripper=1.0)
            driver.read()
        assert driver.counters.sdos == sdos
        driver.stop()  # the jaw keeps its output
        assert arm.drive("wrist_roll").value(0x60FE, 1) & (1 << 16) and driver.read().gripper == 1.0
        driver.enable()
        for k in range(40):
            driver.write(q, TS, gripper=0.0 if k == 0 else None)
            if driver.read().gripper == 0.0:
                break
        assert arm.true_gripper_closure() == 0.0


# --- faults ----------------------------------------------------------------------------------------------
def _move_until_error(driver: CanArmDriver, q: np.ndarray, index: int,
                      periods: int) -> tuple[int, DriverError | None, tuple[str, ...]]:
    """Ramp joint `index` from `q` at 40 % of its speed until the driver reports something: (period, error,
    faults); period 0 is the first write."""
    q = q.copy()
    speed = 0.4 * driver.joints[index].max_velocity
    for k in range(periods):
        q[index] += speed * TS
        try:
            driver.write(q, TS)
            faults = driver.read().faults
        except DriverError as exc:
            return k, exc, exc.faults if isinstance(exc, DeviceFault) else ()
        if faults:
            return k, None, faults
    return periods, None, ()


def _emulated_fault(code: int) -> Any:
    from sim_backends.can_drive import DRIVE_FAULTS

    return DRIVE_FAULTS[code]


LATCHED = [  # (fault, how it is produced, the name reported, the bound in periods)
    ("following error", "following_error", "following error on elbow (node 3)", math.ceil(0.05 / (0.32 * TS)) + 3),
    ("over-current", "over_current", "over-current on elbow (node 3)", 1),
    ("over-voltage", OVER_VOLTAGE, "over-voltage on elbow (node 3)", 1),
    ("over-temperature", OVER_TEMPERATURE, "over-temperature on elbow (node 3)", 1),
    ("host heartbeat lost", HOST_HEARTBEAT_LOST, "node 3 (elbow) lost the host's heartbeat", 1),
]


@pytest.mark.parametrize(("label", "how", "name", "bound"), LATCHED, ids=[c[0] for c in LATCHED])
def test_a_drive_fault_is_a_named_device_fault_then_error_then_emergency_stop_and_recover(
        bench: tuple[Any, CanArmDriver], label: str, how: Any, name: str, bound: int) -> None:
    arm, driver = bench
    q = driver.read().positions
    if isinstance(how, str):
        arm.inject(how, "elbow")
    else:
        with arm.lock:
            arm.drive("elbow").inject(_emulated_fault(how))
    k, error, faults = _move_until_error(driver, q, 2, 40)
    assert error is None and faults == (name,), (k, error, faults)
    assert k <= bound, f"{label} noticed after {k} periods"
    assert driver.state is Lifecycle.ERROR
    assert isinstance(driver.last_error, DeviceFault) and driver.last_error.faults == (name,)
    assert name in str(driver.last_error)
    assert driver.read().faults == (name,)  # latched
    assert driver.counters.emcys >= 1
    driver.emergency_stop()
    truth = arm.true_joint_angles()
    time.sleep(0.05)
    driver.read()
    np.testing.assert_array_equal(arm.true_joint_angles(), truth)
    driver.recover()
    assert driver.state is Lifecycle.INACTIVE and driver.read().faults == ()
    driver.enable()
    driver.write(driver.read().positions, TS)
    assert driver.read().faults == () and driver.state is Lifecycle.ACTIVE


def test_the_host_heartbeat_really_lost_faults_every_drive(bench: tuple[Any, CanArmDriver],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The drives watch the host's heartbeat (0x1016 = 127 << 16 | 500 ms): a host that stops producing it
    (here: its heartbeat task stopped and the SYNC-timed one suppressed) is lost within 500 ms of drive time."""
    _arm, driver = bench
    q = driver.read().positions
    driver._heartbeat_task.stop()
    monkeypatch.setattr(driver, "_host_heartbeat_if_due", lambda: None)
    k, error, faults = _move_until_error(driver, q, 2, 60)
    assert error is None and k <= 0.5 / TS + 6 + 2, (k, error, faults)
    expected = {f"node {i} ({n}) lost the host's heartbeat" for i, n in zip(driver.config.node_ids,
                                                                          driver.config.names, strict=True)}
    for _ in range(3):
        faults = driver.read().faults
    assert set(faults) == expected


NOT_LATCHED = [  # (fault, error type, message, bound in periods)
    ("heartbeat_lost", DeviceTimeout, r"no heartbeat from node 3 \(elbow\) for \d+ ms", math.ceil(0.35 / TS) + 6),
    ("bus_off", DeviceDisconnected, r"bus-off on virtual:", 1),
    # a silent drive: its TPDOs missing past the late budget, or its heartbeat past 350 ms, whichever comes first
    ("silent", DeviceTimeout, r"no TPDO1 and TPDO2 from node 3 \(elbow\) within 10 ms of SYNC \d+; 26 periods|"
     r"no heartbeat from node 3 \(elbow\) for \d+ ms", 26),
]


@pytest.mark.parametrize(("fault", "kind", "message", "bound"), NOT_LATCHED, ids=[c[0] for c in NOT_LATCHED])
def test_a_lost_drive_or_bus_is_a_named_timeout_or_disconnect(bench: tuple[Any, CanArmDriver], fault: str,
                                                             kind: type[DriverError], message: str, bound: int) -> None:
    arm, driver = bench
    q = driver.read().positions
    arm.inject(fault, "elbow")
    start = time.monotonic()
    k, error, faults = _move_until_error(driver, q, 2, 40)
    assert isinstance(error, kind), (k, error, faults)
    assert error.device == arm.device and arm.device in str(error)
    assert re.search(message, str(error)), str(error)
    assert k <= bound and time.monotonic() - start < 1.0, k
    assert driver.state is Lifecycle.ERROR and driver.last_error is error
    start = time.monotonic()
    driver.emergency_stop()  # never raises, never hangs
    assert time.monotonic() - start < 0.5 and driver.state is Lifecycle.ERROR
    if fault == "heartbeat_lost":  # the drive is there: recover and go on
        driver.recover()
        driver.enable()
        driver.write(driver.read().positions, TS)
        assert driver.state is Lifecycle.ACTIVE
    else:
        with pytest.raises(DriverError):
            driver.recover()
        assert driver.state is Lifecycle.ERROR


def test_one_lost_tpdo_is_a_late_period_counted_and_the_arm_goes_on(bench: tuple[Any, CanArmDriver]) -> None:
    """A TPDO1 lost on the wire costs one late period (the drive's last values stand, an event names it),
    not the run; past the late budget in a row it would be a DeviceTimeout (the `silent` case above)."""
    arm, driver = bench
    q = driver.read().positions
    driver.take_link_events()
    arm.inject("tpdo_drop", "elbow")
    k, error, faults = _move_until_error(driver, q, 2, 10)
    assert (k, error, faults) == (10, None, ()) and driver.state is Lifecycle.ACTIVE
    assert driver.link_stats() == {"retries": 0, "late_periods": 1, "longest_late_streak": 1}
    assert driver.counters.missed_tpdos == 1
    [event] = driver.take_link_events()
    assert re.fullmatch(r"late period \(1 in a row, budget 25\): no TPDO1 from node 3 \(elbow\) within 10 ms of "
                        r"SYNC \d+", event), event
    assert driver.link.streak == 0  # the next SYNC's TPDOs came


def test_an_unplugged_bus_is_named_and_the_emergency_stop_does_not_hang(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    arm.unplug()
    start = time.monotonic()
    for _ in range(driver.link.budget):  # late periods: the last state stands
        driver.read()
    assert driver.link.late_periods == driver.link.budget
    with pytest.raises(DeviceTimeout, match=r"no TPDO from any drive \(nodes 1, 2, 3, 4, 5, 6\) within 10 ms"):
        driver.read()
    for action in (driver.read, driver.recover):
        with pytest.raises(DriverError):
            action()
    driver.emergency_stop()
    driver.close()
    assert time.monotonic() - start < 2.0 and driver.state is Lifecycle.CLOSED


def test_a_missing_node_at_open_is_a_timeout_naming_its_id() -> None:
    """The emulated arm has no gripper drive; the driver's table has one at node 6."""
    with emulated_arm(can_entry(None), mode="lockstep", period_s=TS, enable=False) as (arm, _):
        driver = make_driver(can_entry(), arm.device)
        start = time.monotonic()
        with pytest.raises(DeviceTimeout) as err:
            driver.open()
        assert "no boot-up from node 6 (gripper) within 1 s of NMT reset communication" in str(err.value)
        assert "node ID 6" in str(err.value) and err.value.device == arm.device
        assert 1.0 <= time.monotonic() - start < 1.5 and driver.state is Lifecycle.ERROR
        driver.close()


def test_frames_that_are_not_ours_are_counted_and_ignored(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    q = driver.read().positions
    channel = arm.device.partition(":")[2]
    with can.Bus(interface="virtual", channel=channel, receive_own_messages=False) as other:
        for msg in (can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),  # unknown COB-ID
                    can.Message(arbitration_id=0x181, data=b"\x00\x00\x00", is_extended_id=False),  # TPDO1, DLC 3
                    can.Message(arbitration_id=0x283, data=bytes(4), is_extended_id=False),  # TPDO2, DLC 4
                    can.Message(arbitration_id=0x701, data=b"\x05\x05", is_extended_id=False),  # heartbeat, DLC 2
                    can.Message(arbitration_id=0x181, is_remote_frame=True, is_extended_id=False),
                    can.Message(arbitration_id=0x12345, data=b"", is_extended_id=True)):
            other.send(msg)
        time.sleep(0.05)
    for _ in range(3):
        driver.write(q, TS)
        state = driver.read()
    assert driver.counters.ignored_frames >= 6
    assert state.faults == () and driver.state is Lifecycle.ACTIVE
    np.testing.assert_array_less(np.abs(state.positions - q), _resolution(driver) + 1e-12)


def test_stop_ramps_a_moving_arm_to_rest(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    q = driver.read().positions
    speed = 0.9 * np.array([j.max_velocity for j in driver.joints])
    for k in range(1, 30):
        driver.write(q + speed * TS * k, TS)
        moving = driver.read()
    assert np.all(moving.velocities > 0)
    driver.stop()
    state = driver.read()
    assert not state.velocities.any() and np.array_equal(state.planned, state.positions)
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - state.positions), _resolution(driver) + 1e-12)
    # it ramped (at 0x6085 = max acceleration) rather than stopping dead: it went on past the last reading
    assert np.all(state.positions - moving.positions > 0.5 * moving.velocities ** 2 / (
        2 * np.array([j.max_acceleration for j in driver.config.joints])))


def test_a_node_that_is_not_a_402_drive_is_refused_at_open(monkeypatch: pytest.MonkeyPatch) -> None:
    with emulated_arm(can_entry(), mode="lockstep", period_s=TS, enable=False) as (arm, _):
        driver = make_driver(can_entry(), arm.device)
        assert isinstance(driver, CanArmDriver)
        real = driver._sdo_read

        def device_type(drive: Any, index: int, sub: int | None = None) -> int:
            value = real(drive, index, sub)
            return 0x00020191 if (index, drive.id) == (0x1000, 3) else value

        monkeypatch.setattr(driver, "_sdo_read", device_type)
        with pytest.raises(ProtocolError, match=r"node 3 \(elbow\) is not a CiA 402 drive: device type \(0x1000\) "
                                                r"is 0x00020191, its low 16 bits should be 0x0192"):
            driver.open()
        driver.close()


def test_an_sdo_the_drive_refuses_is_a_protocol_error_naming_node_and_object(
        bench: tuple[Any, CanArmDriver]) -> None:
    _arm, driver = bench
    drive = driver._drives[2]
    with pytest.raises(ProtocolError, match=r"node 3 \(elbow\) refused the write of 0x6041 = 1: Code 0x06010002"):
        driver._sdo_write(drive, 0x6041, None, 1)
    assert driver._sdo_read(drive, 0x1000) & 0xFFFF == 0x0192


def test_a_new_period_is_written_to_every_drive(bench: tuple[Any, CanArmDriver]) -> None:
    arm, driver = bench
    q = driver.read().positions
    stamp = driver.read().stamp
    driver.write(q, 0.01)
    state = driver.read()
    assert all(arm.drive(n).ti_ns() == 10_000_000 for n in (*driver.joint_names, "gripper"))
    assert state.stamp == pytest.approx(stamp + 0.01)


def test_a_fault_without_its_emcy_is_named_from_0x603f(bench: tuple[Any, CanArmDriver],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """An EMCY lost on the bus: the statusword in Fault still makes a DeviceFault, named from the drive's 0x603F."""
    arm, driver = bench
    q = driver.read().positions
    monkeypatch.setattr(driver, "_on_emcy", lambda drive, entry: None)
    arm.inject("over_current", "elbow")
    k, error, faults = _move_until_error(driver, q, 2, 5)
    assert error is None and k == 0 and faults == ("over-current on elbow (node 3)",)
    assert isinstance(driver.last_error, DeviceFault) and driver.state is Lifecycle.ERROR


def test_10000_random_frames_crash_neither_the_driver_nor_the_drives(bench: tuple[Any, CanArmDriver]) -> None:
    """Random COB-IDs, DLCs and payloads (seeded), 10,000 of them between periods (100,000 and more in
    `hil bench fuzz_parsers`). Frames on IDs the
    arm does not use are counted and ignored and the arm keeps running; random payloads on its own
    IDs end, at worst, in a named DriverError, never in another exception or a hang."""
    arm, driver = bench
    rng = np.random.default_rng(7)
    q = driver.read().positions
    ours = {base + n for n in range(1, 8) for base in (0x80, 0x180, 0x280, 0x580, 0x700)} | {0x000, 0x080}
    channel = arm.device.partition(":")[2]
    before = driver.counters.ignored_frames
    with can.Bus(interface="virtual", channel=channel, receive_own_messages=False) as other:
        foreign = [i for i in range(0x800) if i not in ours and not 0x600 <= i < 0x680 and not 0x200 <= i < 0x280]
        for k in range(10_000):
            cob = int(rng.choice(foreign))
            dlc = int(rng.integers(0, 9))
            other.send(can.Message(arbitration_id=cob, data=rng.integers(0, 256, dlc, dtype=np.uint8).tobytes(),
                                   is_extended_id=False))
            if k % 2_000 == 1_999:  # the arm runs on in between
                driver.write(q, TS)
                assert driver.read().faults == ()
        for _ in range(3):
            driver.write(q, TS)
            state = driver.read()
        assert driver.state is Lifecycle.ACTIVE and state.faults == ()
        assert driver.counters.ignored_frames - before >= 5_000  # those the driver heard (the rest: the drives)
        np.testing.assert_array_less(np.abs(state.positions - q), _resolution(driver) + 1e-12)
        # random payloads on the arm's own TPDO, EMCY and heartbeat IDs: a named error at worst
        try:
            for _ in range(2_000):
                cob = int(rng.choice([0x181, 0x281, 0x81, 0x701, 0x582]))
                other.send(can.Message(arbitration_id=cob, data=rng.integers(0, 256, int(rng.integers(0, 9)),
                                                                             dtype=np.uint8).tobytes(),
                                       is_extended_id=False))
            for _ in range(3):
                driver.write(q, TS)
                driver.read()
        except DriverError as exc:
            assert arm.device in str(exc)
    driver.emergency_stop()
    stats = arm.stats()
    assert stats["bad_frames_ignored"] > 0 and stats.get("internal_errors", 0) == 0
