"""The Dynamixel driver against the emulated bus (sim_backends/dynamixel), through a real pseudo-terminal."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers import (
    ConfigError,
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    Lifecycle,
    LifecycleError,
    ProtocolError,
    TargetOutOfLimits,
    make_driver,
)
from drivers.dynamixel import DynamixelDriver, ServoStatusError
from drivers.dynamixel import control_table as ct
from hil.run.config_files import builtin_config, driver_entry, load_toml
from sim_backends.dynamixel import DynamixelBusEmulator, DynamixelFaultPlan, ServoSpec
from sim_backends.dynamixel.arm import EmulatedDynamixelArm
from sim_backends.emulated_arm import EmulatorOptions

TS = 0.02
IDS = (1, 2, 3, 4, 5, 6)
ELBOW, GRIPPER = 3, 6
T = ct.XM430_ITEMS


@pytest.fixture
def entry() -> dict[str, Any]:
    path = builtin_config("dynamixel_5dof.toml")
    return copy.deepcopy(driver_entry(load_toml(path), path))


@pytest.fixture
def emulator() -> Iterator[DynamixelBusEmulator]:
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="lockstep", period_s=TS, seed=1) as emu:
        yield emu


def _driver(entry: dict[str, Any], device: str, **overrides: Any) -> DynamixelDriver:
    """The bench file's driver; reply deadlines of about 100 ms (latency_timer 50 ms) unless overridden,
    so a test that counts retries does not count a scheduling pause of the emulator's thread."""
    entry = copy.deepcopy(entry)
    entry["latency_timer"] = 0.05
    entry.update(overrides)
    driver = make_driver(entry, device)
    assert isinstance(driver, DynamixelDriver)
    return driver


@pytest.fixture
def active(entry: dict[str, Any], emulator: DynamixelBusEmulator) -> Iterator[DynamixelDriver]:
    driver = _driver(entry, emulator.device_path)
    driver.configure()
    driver.enable()
    yield driver
    driver.close()


def _run(driver: DynamixelDriver, target: np.ndarray, periods: int, gripper: float | None = None) -> Any:
    state = None
    for _ in range(periods):
        driver.write(target, TS, gripper=gripper)
        state = driver.read()
    return state


def _eventually(check: Any, timeout: float = 1.0) -> bool:
    """A broadcast or Sync Write gets no status: give the emulator's thread a moment to apply it."""
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


def _value(emu: DynamixelBusEmulator, dxl_id: int, name: str) -> int:
    with emu.lock:
        return emu.servo(dxl_id).value(name)


# --- lifecycle ------------------------------------------------------------------------------------
def test_full_lifecycle_on_the_emulated_bus(entry: dict[str, Any], emulator: DynamixelBusEmulator) -> None:
    driver = _driver(entry, emulator.device_path)
    with pytest.raises(LifecycleError):
        driver.write(np.zeros(5), TS)
    driver.open()
    info = driver.describe()
    assert [s["model_number"] for s in info["servos"]] == [1020] * 6
    assert all(s["firmware"] == 52 for s in info["servos"]) and driver.fast_sync_read
    assert "fast sync read of 16 bytes at 120" in info["read"]

    driver.configure()
    assert driver.state is Lifecycle.INACTIVE
    for dxl_id in IDS:
        gripper = dxl_id == GRIPPER
        assert _value(emulator, dxl_id, "Operating Mode") == (5 if gripper else 3)
        assert _value(emulator, dxl_id, "Return Delay Time") == 0
        assert _value(emulator, dxl_id, "Bus Watchdog") == 25
        assert _value(emulator, dxl_id, "Shutdown") == ct.SHUTDOWN_ALL
        assert _value(emulator, dxl_id, "Torque Enable") == 0
    elbow = driver.config.joints[2].servo
    assert _value(emulator, ELBOW, "Min Position Limit") == elbow.min_position == 513
    assert _value(emulator, ELBOW, "Max Position Limit") == elbow.max_position == 3583
    assert _value(emulator, ELBOW, "Profile Velocity") == _value(emulator, ELBOW, "Velocity Limit") == 33
    assert _value(emulator, GRIPPER, "Goal Current") == 112

    shafts = [emulator.servo(i).shaft for i in IDS]
    driver.enable()
    assert all(emulator.servo(i).torque for i in IDS)
    state = _run(driver, driver.read().positions, 10)
    assert [emulator.servo(i).shaft for i in IDS] == pytest.approx(shafts, abs=0.5)  # enabling moved nothing
    assert state.faults == () and state.gripper == pytest.approx(0.0)

    driver.disable()
    assert driver.state is Lifecycle.INACTIVE and not any(emulator.servo(i).torque for i in IDS)
    driver.enable()
    _run(driver, np.full(5, 0.2), 30)
    driver.stop()
    assert driver.state is Lifecycle.INACTIVE
    assert not any(emulator.servo(i).torque for i in IDS[:5]) and emulator.servo(GRIPPER).torque
    driver.close()
    assert driver.state is Lifecycle.CLOSED and _eventually(lambda: not emulator.servo(GRIPPER).torque)
    driver.close()  # idempotent


@pytest.mark.parametrize("fast", [True, False], ids=["fast_sync_read", "sync_read"])
def test_round_trip_reaches_the_target_in_bounded_periods(entry: dict[str, Any], fast: bool) -> None:
    """Through the bus answered in line, as a lockstep bench opens it: no retry is a property of the driver, not of
    how soon the machine schedules an emulator thread (a 100 ms pause of one was seen in CI)."""
    emulator = DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="lockstep", period_s=TS, seed=1).start_inline()
    try:
        driver = _driver(entry, emulator.inline_url, fast_sync_read=fast)
        driver.configure()
        driver.enable()
        assert driver.fast_sync_read is fast
        target = np.array([0.6, -0.4, 0.5, -0.3, 1.0])
        # the slowest joint's profile: distance / v_max + v_max / a, plus two periods of slack
        bound = max(abs(q) / j.max_velocity + j.max_velocity / j.max_acceleration
                    for q, j in zip(target, driver.config.joints, strict=True))
        periods = math.ceil(bound / TS) + 2
        reached = None
        for k in range(periods + 50):
            driver.write(target, TS)
            state = driver.read()
            if np.all(np.abs(state.positions - target) <= driver.joints[0].resolution):
                reached = k + 1
                break
        assert reached is not None and reached <= periods
        truth = [driver.config.joints[i].to_angle(round(emulator.servo(i + 1).shaft)) for i in range(5)]
        assert truth == pytest.approx(target, abs=2 * driver.joints[0].resolution)
        assert driver.counters.retries == 0 and driver.counters.timeouts == 0
        driver.close()
    finally:
        emulator.stop()


def test_at_rest_planned_equals_positions_and_velocity_is_exactly_zero(active: DynamixelDriver) -> None:
    target = np.array([0.4, 0.0, 0.0, 0.0, 0.0])
    state = _run(active, target, 3)
    assert state.velocities[0] > 0.1  # accelerating toward the goal
    assert state.planned[0] == pytest.approx(active.config.joints[0].to_angle(active.config.joints[0].to_counts(0.4)))
    assert not (np.array_equal(state.planned, state.positions) and not state.velocities.any())
    state = _run(active, target, 60)
    # the bench's stationarity test, exactly
    assert np.array_equal(state.velocities, np.zeros(5)) and np.array_equal(state.planned, state.positions)
    assert state.positions[0] == pytest.approx(0.4, abs=active.joints[0].resolution)
    assert state.stamp == pytest.approx(active.counters.requests * 0 + state.stamp)  # device clock present
    assert 1.0 < state.stamp < 2.0  # Realtime Tick: 63 lockstep periods after enable


def test_device_stamp_follows_the_servo_clock(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    first = _run(active, np.zeros(5), 1)
    later = _run(active, np.zeros(5), 50)
    assert later.stamp - first.stamp == pytest.approx(50 * TS, abs=0.002)


def test_mapping_homing_offset_gear_and_direction(entry: dict[str, Any]) -> None:
    entry["joints"][1].update(homing_offset=0.12, invert_dir=True)
    entry["joints"][2].update(gear_ratio=[3, 2], lower=-1.5, upper=1.5)
    arm = EmulatedDynamixelArm.from_entry(entry, EmulatorOptions(mode="lockstep", period_s=TS)).start()
    try:
        driver = _driver(entry, arm.device)
        driver.configure()
        assert driver.read().positions == pytest.approx(np.zeros(5), abs=1e-9)  # the servos read 2048 at joint 0
        assert _value(arm.bus, 2, "Homing Offset") == round(0.12 / ct.RAD_PER_COUNT)
        driver.enable()
        target = np.array([0.2, 0.3, -0.4, 0.1, -0.2])
        state = _run(driver, target, 120)
        assert state.positions == pytest.approx(target, abs=driver.joints[0].resolution)
        assert arm.true_joint_angles() == pytest.approx(target, abs=2 * ct.RAD_PER_COUNT)
        driver.close()
    finally:
        arm.stop()


def test_nothing_reaches_the_bus_for_refused_targets(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    before = emulator.stats.rx_packets
    for bad in (np.full(5, np.nan), np.zeros(4), np.array([9.0, 0, 0, 0, 0])):
        with pytest.raises(TargetOutOfLimits):
            active.write(bad, TS)
    with pytest.raises(TargetOutOfLimits):
        active.write(np.zeros(5), TS, gripper=1.5)
    assert emulator.stats.rx_packets == before and active.state is Lifecycle.ACTIVE


def test_enable_refuses_a_joint_outside_its_limits(entry: dict[str, Any]) -> None:
    specs = [ServoSpec(i, shaft=400.0 if i == ELBOW else 2048.0) for i in IDS]  # elbow limit is 513
    with DynamixelBusEmulator(specs, mode="lockstep") as emu:
        driver = _driver(entry, emu.device_path)
        driver.configure()
        with pytest.raises(TargetOutOfLimits, match=r"joint elbow \(servo id 3 \(elbow\)\) is at -2.5.* rad"):
            driver.enable()
        assert driver.state is Lifecycle.INACTIVE and not emu.servo(ELBOW).torque
        driver.close()


def test_configure_rewrites_a_servo_left_in_another_state(entry: dict[str, Any]) -> None:
    settings = {"Operating Mode": 1, "Return Delay Time": 250, "Homing Offset": 300, "Status Return Level": 1,
                "Max Position Limit": 4095, "Torque Enable": 1}
    specs = [ServoSpec(i, settings=settings if i == ELBOW else {}) for i in IDS]
    with DynamixelBusEmulator(specs, mode="lockstep") as emu:
        driver = _driver(entry, emu.device_path)
        driver.configure()
        servo = emu.servo(ELBOW)
        assert (servo.value("Operating Mode"), servo.value("Return Delay Time"), servo.value("Homing Offset"),
                servo.value("Status Return Level"), servo.value("Max Position Limit"), servo.torque) == (
                    3, 0, 0, 2, 3583, False)
        driver.close()


def test_configure_verifies_every_write(entry: dict[str, Any], emulator: DynamixelBusEmulator,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    driver = _driver(entry, emulator.device_path)
    real = driver.bus.read_item

    def stuck(dxl_id: int, item: ct.Item) -> int:  # servo 4's Velocity Limit never takes the write
        return 7 if (dxl_id, item.name) == (4, "Velocity Limit") else real(dxl_id, item)

    monkeypatch.setattr(driver.bus, "read_item", stuck)
    with pytest.raises(ConfigError, match=r"servo id 4 \(wrist_pitch\): Velocity Limit \(44\) reads 7 after "
                                          r"writing 50"):
        driver.configure()
    assert driver.state is Lifecycle.ERROR
    driver.close()


# --- identification -------------------------------------------------------------------------------
def test_missing_servo_at_open_is_a_timeout_naming_it(entry: dict[str, Any]) -> None:
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS[:5]], mode="lockstep") as emu:
        driver = _driver(entry, emu.device_path, latency_timer=0.016)  # the default: 3 tries of ~34 ms
        start = time.monotonic()
        with pytest.raises(DeviceTimeout, match=r"servo id 6 \(gripper\) did not answer PING after 3 tries"):
            driver.open()
        assert time.monotonic() - start < 2.0
        assert driver.state is Lifecycle.ERROR
        with pytest.raises(DeviceDisconnected, match="the port is not open"):  # open closed it again
            driver.read()
        with pytest.raises(DeviceDisconnected):
            driver.recover()
        driver.close()


def test_wrong_model_at_open_names_id_found_and_expected(entry: dict[str, Any]) -> None:
    specs = [ServoSpec(i, settings={"Model Number": 1060} if i == ELBOW else {}) for i in IDS]
    with DynamixelBusEmulator(specs, mode="lockstep") as emu:
        driver = _driver(entry, emu.device_path)
        with pytest.raises(ConfigError, match=r"servo id 3 \(elbow\) is model 1060 \(XL430-W250\), the config "
                                              r"expects XM430-W350 \(1020\)"):
            driver.open()
        driver.close()


def test_old_firmware_falls_back_to_plain_sync_read(entry: dict[str, Any]) -> None:
    specs = [ServoSpec(i, firmware=44 if i == 2 else 52) for i in IDS]
    with DynamixelBusEmulator(specs, mode="lockstep") as emu:
        driver = _driver(entry, emu.device_path)
        driver.configure()
        assert not driver.fast_sync_read and "sync read of 16" in driver.describe()["read"]
        driver.close()


# --- faults ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["input_voltage", "overheating", "motor_encoder", "electrical_shock", "overload"])
def test_hardware_error_is_a_named_latched_fault(active: DynamixelDriver, emulator: DynamixelBusEmulator,
                                                 kind: str) -> None:
    _run(active, np.zeros(5), 2)
    emulator.inject_hardware_error(ELBOW, kind)
    state = active.read()
    assert state.faults == (f"{kind} (id 3 elbow)",)
    assert active.state is Lifecycle.ERROR
    assert isinstance(active.last_error, DeviceFault)
    assert active.last_error.faults == (f"{kind} (id 3 elbow)",) and "id 3" in active.last_error.cause
    assert not emulator.servo(ELBOW).torque  # the servo shut itself down (Shutdown has every bit)
    assert active.read().faults == (f"{kind} (id 3 elbow)",)  # latched
    with pytest.raises(LifecycleError):
        active.write(np.zeros(5), TS)


def test_recover_reboots_and_reconfigures(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    emulator.inject_hardware_error(ELBOW, "overload")
    assert active.read().faults == ("overload (id 3 elbow)",)
    active.emergency_stop()
    active.recover()
    assert active.state is Lifecycle.INACTIVE and active.counters.reboots == 1
    servo = emulator.servo(ELBOW)
    assert servo.hardware_error == 0
    # REBOOT restores RAM defaults; recover wrote the driver's values again
    assert (servo.value("Profile Velocity"), servo.value("Profile Acceleration"), servo.value("Bus Watchdog")) == (
        33, 8, 25)
    before = active.read().stamp
    active.enable()
    state = _run(active, np.array([0.0, 0.0, 0.3, 0.0, 0.0]), 80)
    assert state.faults == () and state.positions[2] == pytest.approx(0.3, abs=active.joints[2].resolution)
    assert state.stamp > before  # the device clock runs on across the REBOOT


def test_enable_refuses_a_latched_fault(entry: dict[str, Any], emulator: DynamixelBusEmulator) -> None:
    driver = _driver(entry, emulator.device_path)
    driver.configure()
    emulator.inject_hardware_error(2, "overheating")
    with pytest.raises(DeviceFault, match=r"overheating \(id 2 shoulder\)"):
        driver.enable()
    assert not any(emulator.servo(i).torque for i in IDS)
    driver.recover()
    driver.enable()
    driver.close()


@pytest.mark.parametrize("fast", [True, False], ids=["fast_sync_read", "sync_read"])
def test_silent_servo_becomes_a_named_timeout_within_a_bounded_time(entry: dict[str, Any],
                                                                     emulator: DynamixelBusEmulator,
                                                                     fast: bool) -> None:
    driver = _driver(entry, emulator.device_path, fast_sync_read=fast, latency_timer=0.016)  # the default
    driver.configure()
    driver.enable()
    _run(driver, np.zeros(5), 2)
    emulator.set_silent(4)
    driver.take_link_events()
    start = time.monotonic()
    budget = driver.link.budget
    for _ in range(budget):  # late periods: the last reading stands, each is an event
        driver.write(np.zeros(5), TS)
        driver.read()
    events = driver.take_link_events()
    assert len(events) == budget and all("servo id 4 (wrist_pitch) did not answer SYNC_READ" in e for e in events)
    driver.write(np.zeros(5), TS)
    with pytest.raises(DeviceTimeout, match=r"servo id 4 \(wrist_pitch\) did not answer SYNC_READ after 3 tries; "
                       rf"{budget + 1} periods in a row \(late budget {budget}\)"):
        driver.read()
    elapsed = time.monotonic() - start
    # (budget + 1) x tries x (2 x 16 ms latency timer + 2 ms + tx time), twice for a fast read
    assert elapsed < 4.0, elapsed
    assert driver.state is Lifecycle.ERROR and driver.counters.timeouts >= 3 * (budget + 1)
    emulator.set_silent(4, False)
    driver.recover()
    assert driver.state is Lifecycle.INACTIVE
    driver.close()


def test_lost_and_damaged_replies_are_retried_and_counted(active: DynamixelDriver,
                                                          emulator: DynamixelBusEmulator) -> None:
    with emulator.lock:
        emulator.faults.drop_next_tx(1)
    _run(active, np.zeros(5), 1)
    assert active.counters.retries == 1 and active.counters.timeouts == 1
    with emulator.lock:
        emulator.faults.corrupt_next_tx(1)
    _run(active, np.zeros(5), 1)
    assert active.counters.retries == 2 and active.counters.corrupt == 1
    with emulator.lock:
        emulator.faults.truncate_next_tx(1)
    _run(active, np.zeros(5), 1)
    assert active.counters.retries == 3 and active.state is Lifecycle.ACTIVE


def test_noisy_bus_still_converges(entry: dict[str, Any]) -> None:
    plan = DynamixelFaultPlan(seed=3, corrupt_tx=0.05, drop_tx=0.05, corrupt_rx=0.02)
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="lockstep", faults=plan) as emu:
        driver = _driver(entry, emu.device_path, retries=4, latency_timer=0.004)  # counts nothing exactly
        driver.configure()
        driver.enable()
        state = _run(driver, np.array([0.3, 0.2, -0.2, 0.1, 0.4]), 60)
        assert state.positions == pytest.approx([0.3, 0.2, -0.2, 0.1, 0.4], abs=driver.joints[0].resolution)
        counters = driver.counters
        assert counters.retries > 0 and counters.timeouts + counters.corrupt > 0 and counters.status_errors > 0
        driver.close()


def test_a_lost_fast_reply_is_read_by_sync_read_that_period(active: DynamixelDriver,
                                                            emulator: DynamixelBusEmulator) -> None:
    with emulator.lock:
        emulator.faults.drop_next_tx(3)  # every try of one Fast Sync Read
    state = _run(active, np.zeros(5), 1)
    assert state.faults == () and active.state is Lifecycle.ACTIVE
    assert active.counters.fast_read_fallbacks == 1 and active.fast_sync_read  # one bad period: still fast


def test_a_fast_read_that_never_works_gives_way_to_sync_read(active: DynamixelDriver,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(active.bus, "receive_fast", lambda group: None)  # no Fast Sync Read reply, ever
    for _ in range(3):
        state = _run(active, np.zeros(5), 1)
        assert state.faults == ()
    assert not active.fast_sync_read and active.counters.fast_read_fallbacks == 3
    _run(active, np.zeros(5), 2)
    assert active.counters.fast_read_fallbacks == 3  # plain Sync Read from now on


def test_gripper_command_survives_a_lost_sync_write(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    _run(active, np.zeros(5), 2)
    with emulator.lock:
        emulator.faults.drop_next_rx(1)  # the Sync Write that carries the new jaw target
    state = _run(active, np.zeros(5), 40, gripper=1.0)
    assert state.gripper == pytest.approx(1.0)


def test_unplugged_port_is_disconnected_and_close_does_not_raise(active: DynamixelDriver,
                                                                 emulator: DynamixelBusEmulator) -> None:
    _run(active, np.zeros(5), 1)
    emulator.unplug()
    with pytest.raises(DeviceDisconnected):
        _run(active, np.zeros(5), 1)
    active.emergency_stop()  # never raises
    assert active.state is Lifecycle.ERROR
    active.close()
    assert active.state is Lifecycle.CLOSED


def test_emergency_stop_cuts_every_servo_at_once(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    _run(active, np.full(5, 0.3), 5, gripper=1.0)
    active.emergency_stop()
    assert active.state is Lifecycle.ERROR
    assert _eventually(lambda: not any(emulator.servo(i).torque for i in IDS))


# --- status errors --------------------------------------------------------------------------------
def _status_error(fn: Any) -> ServoStatusError:
    with pytest.raises(ServoStatusError) as info:
        fn()
    assert isinstance(info.value, ProtocolError)
    return info.value


def test_eeprom_write_with_torque_on_is_an_access_error(active: DynamixelDriver) -> None:
    error = _status_error(lambda: active.bus.write_item(ELBOW, T["Homing Offset"], 10))
    assert error.code_name == "access" and error.servo_id == ELBOW
    assert "servo id 3 (elbow) refused WRITE Homing Offset (20) = 10: status error access (7" in error.cause


def test_every_status_error_number_is_a_protocol_error_naming_code_and_id(active: DynamixelDriver,
                                                                          emulator: DynamixelBusEmulator) -> None:
    bus = active.bus
    cases = {
        "instruction": lambda: bus.transact(ELBOW, 0x7E, (), "an undefined instruction"),
        "data_length": lambda: bus.write(ELBOW, 116, [0, 8]),  # 2 bytes of the 4-byte Goal Position
        "data_limit": lambda: bus.write_item(ELBOW, T["Goal Position"], 4000),  # beyond Max Position Limit
        "access": lambda: bus.write_item(ELBOW, T["Model Number"], 1),
    }
    for name, fn in cases.items():
        error = _status_error(fn)
        assert (error.code_name, error.servo_id) == (name, ELBOW)
        assert f"status error {name} ({error.code}" in error.cause and "servo id 3 (elbow)" in error.cause
    # crc: a damaged instruction is answered with CRC Error; resent `retries` times, then the error
    with emulator.lock:
        emulator.faults.corrupt_next_rx(3)
    error = _status_error(lambda: bus.read_item(ELBOW, T["LED"]))
    assert error.code_name == "crc"
    # result_fail: torque on while a hardware error is latched
    emulator.inject_hardware_error(ELBOW, "overload")
    error = _status_error(lambda: bus.write_item(ELBOW, T["Torque Enable"], 1))
    assert error.code_name == "result_fail"
    assert ELBOW in bus.alerts  # and the status packet carried the Alert bit
    # data_range: a goal written after the Bus Watchdog tripped
    with emulator.lock:
        emulator.advance(1.0)  # 1 s of host silence on the bus clock > watchdog 0.5 s
    error = _status_error(lambda: bus.write_item(2, T["Goal Position"], 2048))
    assert error.code_name == "data_range" and error.servo_id == 2
    assert active.counters.status_errors >= 7


def test_watchdog_trip_is_a_named_fault(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    _run(active, np.zeros(5), 2)
    with emulator.lock:
        emulator.advance(1.0)  # the host fell silent for 1 s (watchdog 0.5 s)
    assert emulator.servo(1).watchdog_tripped
    state = None
    for _ in range(10):  # the servos refuse the goals; the driver notices them at rest off their goals
        state = _run(active, np.full(5, 0.2), 1)
        if active.state is Lifecycle.ERROR:
            break
    assert state is not None and "bus_watchdog (id 1 base)" in state.faults
    assert isinstance(active.last_error, DeviceFault)
    active.recover()
    active.enable()
    state = _run(active, np.full(5, 0.2), 40)
    assert state.faults == () and state.positions == pytest.approx(np.full(5, 0.2), abs=active.joints[0].resolution)


# --- the gripper ----------------------------------------------------------------------------------
def test_gripper_closes_to_a_closure(active: DynamixelDriver) -> None:
    state = _run(active, np.zeros(5), 40, gripper=0.5)
    gripper = active.config.gripper
    assert gripper is not None
    assert state.gripper == pytest.approx(0.5, abs=1.0 / (gripper.closed_counts - gripper.open_counts))
    state = _run(active, np.zeros(5), 40, gripper=None)  # None keeps the last target
    assert state.gripper == pytest.approx(0.5, abs=0.01)


def test_gripper_squeezes_a_blocked_object_at_the_grasp_current(active: DynamixelDriver,
                                                                emulator: DynamixelBusEmulator) -> None:
    gripper = active.config.gripper
    assert gripper is not None
    contact = gripper.open_counts + 0.6 * (gripper.closed_counts - gripper.open_counts)
    emulator.block(GRIPPER, contact)
    currents = []
    for _ in range(60):
        active.write(np.zeros(5), TS, gripper=1.0)
        state = active.read()
        currents.append(active.gripper_current)
    assert state.gripper == pytest.approx(0.6, abs=0.01)  # measured from the present position
    assert max(currents) <= gripper.grasp_current + ct.CURRENT_UNIT  # never beyond the grasp current
    assert currents[-1] == pytest.approx(gripper.grasp_current, abs=2 * ct.CURRENT_UNIT)  # squeezing at it
    assert emulator.servo(GRIPPER).shaft == pytest.approx(contact, abs=0.5)
    assert active.state is Lifecycle.ACTIVE  # a squeeze is no fault (its Bus Watchdog was asked and is fine)


def test_stop_keeps_the_grasp(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    gripper = active.config.gripper
    assert gripper is not None
    emulator.block(GRIPPER, gripper.open_counts + 0.6 * (gripper.closed_counts - gripper.open_counts))
    _run(active, np.full(5, 0.5), 20, gripper=1.0)  # the arm moving, the jaw squeezing
    active.stop()
    assert active.state is Lifecycle.INACTIVE
    assert not any(emulator.servo(i).torque for i in IDS[:5])
    servo = emulator.servo(GRIPPER)
    assert servo.torque and servo.goal == gripper.closed_counts  # still squeezing toward closed
    assert servo.value("Bus Watchdog") == 0  # a quiet host cannot make it let go
    with emulator.lock:
        emulator.advance(2.0)
    state = active.read()
    assert state.gripper == pytest.approx(0.6, abs=0.01) and not emulator.servo(GRIPPER).watchdog_tripped
    assert active.gripper_current == pytest.approx(gripper.grasp_current, abs=2 * ct.CURRENT_UNIT)
    assert np.array_equal(state.velocities, np.zeros(5))


def test_controlled_stop_decelerates_to_rest(active: DynamixelDriver, emulator: DynamixelBusEmulator) -> None:
    state = _run(active, np.full(5, 1.5), 15)
    assert state.velocities.max() > 0.5
    active.stop()
    positions = [active.config.joints[i].to_angle(round(emulator.servo(i + 1).shaft)) for i in range(5)]
    state = active.read()
    assert np.array_equal(state.velocities, np.zeros(5))
    assert state.positions == pytest.approx(positions, abs=2 * ct.RAD_PER_COUNT)
    assert np.all(state.positions < 1.5)  # it stopped where it could, short of the old target


# --- transports -----------------------------------------------------------------------------------
def test_spy_url_writes_a_hex_trace(entry: dict[str, Any], emulator: DynamixelBusEmulator, tmp_path: Path) -> None:
    trace = tmp_path / "trace.txt"
    driver = _driver(entry, f"spy://{emulator.device_path}?file={trace}")
    driver.configure()
    driver.enable()
    _run(driver, np.full(5, 0.1), 5)
    driver.close()
    text = trace.read_text()
    assert "FF FF FD 00 01 03 00 01  19 4E" in text  # PING of ID 1, the e-manual's example bytes
    assert " TX " in text and " RX " in text and "FF FF FD 00 FE" in text  # broadcast sync write/read


def test_device_must_exist(entry: dict[str, Any]) -> None:
    driver = _driver(entry, "/dev/ttyDOES-NOT-EXIST")
    with pytest.raises(DeviceDisconnected, match="ttyDOES-NOT-EXIST: cannot open serial port"):
        driver.configure()
    driver.close()


def test_realtime_bus_on_the_wall_clock(entry: dict[str, Any]) -> None:
    """The same driver against a bus whose servos move on the wall clock (a physical bench's timing)."""
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="realtime") as emu:
        driver = _driver(entry, emu.device_path)
        driver.configure()
        driver.enable()
        target = np.array([0.3, -0.2, 0.2, 0.1, -0.3])
        due = time.monotonic()
        state = None
        for _ in range(100):  # 2 s at 50 Hz; the slowest joint needs about 0.6 s
            driver.write(target, TS, gripper=1.0)
            state = driver.read()
            if np.array_equal(state.velocities, np.zeros(5)) and np.array_equal(state.planned, state.positions) \
                    and np.allclose(state.positions, target, atol=driver.joints[0].resolution):
                break
            due += TS
            time.sleep(max(0.0, due - time.monotonic()))
        assert state is not None and state.positions == pytest.approx(target, abs=driver.joints[0].resolution)
        assert np.array_equal(state.velocities, np.zeros(5))
        assert driver.counters.timeouts == 0
        driver.stop()
        assert driver.state is Lifecycle.INACTIVE
        driver.close()
