"""The pulse-card driver against the emulated card, through a real pseudo-terminal."""

from __future__ import annotations

import copy
import math
import os
import re
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import serial
from scripted_card import ScriptedCard

from drivers import (
    ConfigError,
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    Lifecycle,
    LifecycleError,
    ProtocolError,
    TargetOutOfLimits,
    available_drivers,
    make_driver,
)
from drivers.pulse_card import PulseCardDriver
from drivers.pulse_card.wire import encode_frame
from sim_backends.pulse_card import FaultPlan, PulseCardEmulator

TS = 0.02
AXES = 6  # the built-in bench file's 5 joints and its gripper


@pytest.fixture
def emulator() -> Iterator[PulseCardEmulator]:
    with PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=1) as emu:
        yield emu


def _driver(entry: dict[str, Any], device: str, **overrides: Any) -> PulseCardDriver:
    entry = copy.deepcopy(entry)
    joint_overrides = overrides.pop("joints", {})
    entry.update(overrides)
    for joint in entry["joints"]:
        joint.update(joint_overrides)
    driver = make_driver(entry, device)
    assert isinstance(driver, PulseCardDriver)
    return driver


@pytest.fixture
def active(arm_entry: dict[str, Any], emulator: PulseCardEmulator) -> Iterator[PulseCardDriver]:
    driver = _driver(arm_entry, emulator.device_path)
    driver.configure()
    driver.enable()
    yield driver
    driver.close()


def _hold(driver: PulseCardDriver, target: np.ndarray, periods: int) -> None:
    for _ in range(periods):
        driver.write(target, TS)
        driver.read()


def test_registry_names_the_pulse_card() -> None:
    assert "pulse_card" in available_drivers()


def test_unknown_driver_lists_available(arm_entry: dict[str, Any]) -> None:
    with pytest.raises(ConfigError, match=r"unknown driver 'steppy'; available: .*pulse_card"):
        make_driver({**arm_entry, "driver": "steppy"}, "/dev/null")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"joints": []}, r"joints: expected a non-empty list, got \[\]$"),
        ({"baudrate": "fast"}, r"baudrate: expected an integer, got 'fast'$"),
        ({"retries": -1}, r"retries: expected a value >= 0, got -1$"),
        ({"joints": [{"name": "j", "lower": 1.0, "upper": 0.0}]},
         r"joints\[0\]\.lower: expected a value below upper \(0.0\), got 1.0$"),
        ({"joints": [{"name": "j", "lower": -1, "upper": 1, "microsteps": 3}]},
         r"joints\[0\]\.microsteps: expected a power of two, got 3$"),
        ({"joints": [{"lower": -1, "upper": 1}]}, r"joints\[0\]\.name: expected a value \(the key is required\)"),
        ({"joints": [{"name": "j", "lower": -1, "upper": 1, "gear_ratio": [1, 0]}]},
         r"joints\[0\]\.gear_ratio: expected a positive number or \[num, den\], got \[1, 0\]$"),
    ],
)
def test_bad_config_is_named(arm_entry: dict[str, Any], change: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make_driver({**arm_entry, **change}, "/dev/ttyUSB9")


def test_missing_port_gives_clear_error(arm_entry: dict[str, Any]) -> None:
    driver = make_driver(arm_entry, "/dev/does-not-exist")
    with pytest.raises(DeviceDisconnected, match="/dev/does-not-exist: cannot open serial port"):
        driver.open()
    assert driver.state is Lifecycle.ERROR


def test_identity_and_joint_description(active: PulseCardDriver) -> None:
    info = active.describe()
    assert info["model"] == "HIL-PULSECARD" and info["lockstep"] is True
    assert active.joint_names == ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")
    # 200 steps x 16 microsteps x 10:1 gear = 32000 steps per joint turn.
    assert active.joints[0].resolution == pytest.approx(2 * np.pi / 32000, rel=1e-15)


def test_lifecycle_order_is_enforced(arm_entry: dict[str, Any], emulator: PulseCardEmulator) -> None:
    driver = _driver(arm_entry, emulator.device_path)
    with pytest.raises(LifecycleError, match="cannot write in state unconfigured"):
        driver.write(np.zeros(5), TS)
    driver.configure()
    assert driver.state is Lifecycle.INACTIVE
    with pytest.raises(LifecycleError, match="cannot write in state inactive"):
        driver.write(np.zeros(5), TS)
    driver.enable()
    assert driver.state is Lifecycle.ACTIVE
    driver.disable()
    assert driver.state is Lifecycle.INACTIVE
    driver.close()
    assert driver.state is Lifecycle.CLOSED
    driver.close()  # idempotent


def test_commanded_angle_reached_within_one_step(arm_entry: dict[str, Any], emulator: PulseCardEmulator) -> None:
    driver = _driver(arm_entry, emulator.device_path, joints={"min_velocity": 0.0})
    driver.configure()
    driver.enable()
    goal = np.radians([12.345, -7.77, 33.3, -45.0, 100.001])
    for _ in range(150):
        driver.write(goal, TS)
        state = driver.read()
    for i, joint in enumerate(driver.joints):
        assert abs(state.positions[i] - goal[i]) <= joint.resolution
        # The measured angle is the card's integer counter times the step angle, exactly.
        assert state.positions[i] == emulator.card.axes[i].position * joint.resolution
    assert np.all(np.abs(state.residual) <= np.array([j.resolution for j in driver.joints]) / 2)
    assert np.all(state.velocities == 0.0)
    driver.close()


def test_rate_below_minimum_is_truncated_and_just_above_moves(active: PulseCardDriver,
                                                               emulator: PulseCardEmulator) -> None:
    q = active.joints[0].resolution
    min_rate = active.config.joints[0].axis_config(0).min_rate  # steps/s: 0.05 rad/s -> 127
    just_above = math.ceil(min_rate * TS)  # 3 steps in 20 ms = 150 steps/s
    target = np.zeros(5)
    target[0] = (just_above - 1) * q  # 100 steps/s: below the start rate
    _hold(active, target, 10)
    assert emulator.card.axes[0].position == 0
    state = active.read()
    assert state.positions[0] == 0.0 and "truncated" in state.flags
    target[0] = just_above * q
    active.write(target, TS)
    state = active.read()
    assert state.positions[0] == just_above * q and "truncated" not in state.flags
    assert emulator.card.axes[0].position == just_above


def test_dropped_request_is_retransmitted_and_moves_once(active: PulseCardDriver,
                                                         emulator: PulseCardEmulator) -> None:
    # 5 steps in 20 ms is above the start rate and within the acceleration limit: one MOVE.
    target = np.zeros(5)
    target[1] = 5 * active.joints[1].resolution
    emulator.faults.drop_next_rx(1)
    active.write(target, TS)
    assert active.counters.retransmits == 1
    assert emulator.card.axes[1].position == 5
    assert emulator.stats.dropped_rx == 1


def test_lost_reply_is_deduplicated_by_the_card(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    target = np.zeros(5)
    target[2] = -4 * active.joints[2].resolution
    emulator.faults.drop_next_tx(1)
    active.write(target, TS)
    state = active.read()
    assert active.counters.retransmits == 1
    assert emulator.card.axes[2].position == -4  # executed exactly once, not twice
    assert state.positions[2] == -4 * active.joints[2].resolution
    active.disable()  # a fresh exchange: its STATUS poll shows the card's duplicate counter
    active.read()
    assert active.counters.card_duplicates == 1


def test_corrupted_frames_both_ways_are_absorbed(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    target = np.zeros(5)
    target[3] = 4 * active.joints[3].resolution
    emulator.faults.corrupt_next_rx(1)
    active.write(target, TS)
    assert emulator.card.axes[3].position == 4
    target[3] = 10 * active.joints[3].resolution
    emulator.faults.corrupt_next_tx(1)
    active.write(target, TS)
    assert emulator.card.axes[3].position == 10
    assert active.counters.retransmits == 2
    active.disable()
    active.read()
    assert active.counters.card_crc_errors == 1  # the corrupted request, counted by the card
    assert active.counters.card_duplicates == 1  # the retransmit after the corrupted reply
    assert active.counters.host_crc_errors + active.counters.stale_replies >= 1


def test_random_corruption_at_a_realistic_rate_is_absorbed(arm_entry: dict[str, Any]) -> None:
    plan = FaultPlan(corrupt_rx=0.02, corrupt_tx=0.02, drop_rx=0.01, drop_tx=0.01, seed=7)
    with PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=7, faults=plan) as emu:
        driver = _driver(arm_entry, emu.device_path, reply_timeout=0.02)
        driver.configure()
        driver.enable()
        goal = np.radians([10.0, -10.0, 20.0, -20.0, 30.0])
        start = driver.read().positions
        for k in range(1, 201):
            driver.write(start + (goal - start) * min(1.0, k / 150), TS)
            driver.read()
        steps = [emu.card.axes[i].position for i in range(5)]
        expected = [round(g / j.resolution) for g, j in zip(goal, driver.joints, strict=True)]
        assert steps == expected
        assert driver.counters.retransmits > 0
        driver.close()


def test_watchdog_latches_and_clear_fault_recovers(arm_entry: dict[str, Any]) -> None:
    with PulseCardEmulator(n_axes=AXES, mode="realtime") as emulator:
        driver = _driver(arm_entry, emulator.device_path, watchdog=0.1)
        driver.configure()
        driver.enable()
        driver.write(np.full(5, 0.01), TS)
        time.sleep(0.35)
        with pytest.raises(DeviceFault, match="watchdog") as info:
            driver.write(np.full(5, 0.02), TS)
        assert "watchdog" in info.value.faults
        assert driver.state is Lifecycle.ERROR
        assert driver.read().faults == ("watchdog",)
        driver.recover()
        assert driver.state is Lifecycle.INACTIVE
        driver.enable()
        driver.write(np.full(5, 0.02), TS)
        assert driver.read().faults == ()
        driver.close()


def test_a_lockstep_card_is_enabled_without_its_watchdog(arm_entry: dict[str, Any],
                                                         emulator: PulseCardEmulator) -> None:
    """Between a lockstep card's requests nothing moves: a host slower than the watchdog (a loaded machine)
    is no hazard, and the driver enables it with the watchdog off."""
    driver = _driver(arm_entry, emulator.device_path, watchdog=0.1)
    driver.configure()
    driver.enable()
    assert emulator.card.watchdog_ms == 0
    driver.write(np.full(5, 0.01), TS)
    time.sleep(0.3)  # three watchdogs of host silence
    driver.write(np.full(5, 0.02), TS)
    assert driver.read().faults == () and driver.state is Lifecycle.ACTIVE
    driver.close()


def test_stalled_axis_is_reported_by_joint_name(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    emulator.stall_axis(2)
    target = np.zeros(5)
    with pytest.raises(DeviceFault, match=r"stall \(elbow\)"):
        for k in range(1, 60):
            target[2] = k * 0.01
            active.write(target, TS)
    assert active.state is Lifecycle.ERROR


def test_limit_switch_is_reported(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    emulator.set_limit_switch(0, at_steps=500, direction=+1)
    target = np.zeros(5)
    with pytest.raises(DeviceFault, match=r"limit \(base\)"):
        for k in range(1, 60):
            target[0] = k * 0.01
            active.write(target, TS)


def test_target_outside_limits_is_refused_without_motion(active: PulseCardDriver,
                                                         emulator: PulseCardEmulator) -> None:
    target = np.zeros(5)
    target[1] = 2.0  # shoulder upper limit is 1.571 rad
    requests = active.counters.requests
    with pytest.raises(TargetOutOfLimits, match=r"target 2 rad for joint shoulder outside \[-1.571, 1.571\]"):
        active.write(target, TS)
    with pytest.raises(TargetOutOfLimits, match="expected 5 joint targets"):
        active.write(np.zeros(4), TS)
    with pytest.raises(TargetOutOfLimits, match="joint base"):
        active.write(np.array([np.nan, 0, 0, 0, 0]), TS)
    assert active.counters.requests == requests
    assert active.state is Lifecycle.ACTIVE


def test_emergency_stop_latches_and_recovers(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    active.write(np.full(5, 0.02), TS)
    active.emergency_stop()
    assert active.state is Lifecycle.ERROR
    assert "estop" in active.read().faults
    active.recover()
    active.enable()
    active.write(np.full(5, 0.03), TS)
    assert active.read().faults == ()


def test_controlled_stop_ramps_down_to_rest(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    start = active.read().positions
    for k in range(1, 40):
        active.write(start + 0.012 * k, TS)  # 0.6 rad/s on every joint
        state = active.read()
    assert np.all(np.abs(state.velocities) > 0.5)
    active.stop()
    assert active.state is Lifecycle.INACTIVE
    state = active.read()
    assert np.all(state.velocities == 0.0)
    assert "enabled" not in state.flags


def test_controlled_stop_on_a_real_time_card_paces_its_ramp(arm_entry: dict[str, Any]) -> None:
    """A real-time card executes one segment per period: a ramp sent back to back overfills its
    queue (QUEUE_FULL), and the stop would fall back to an emergency stop. A 4-segment queue makes
    that certain (the emulated card's 16 overflowed only when the arm ran near full speed)."""
    with PulseCardEmulator(n_axes=AXES, mode="realtime") as emu:
        emu.card.queue_capacity = 4
        driver = _driver(arm_entry, emu.device_path)
        driver.configure()
        driver.enable()
        start = driver.read().positions
        t0 = time.monotonic()
        for k in range(1, 40):
            driver.write(start + 0.014 * k, TS)  # 0.7 rad/s on every joint
            time.sleep(max(0.0, t0 + k * TS - time.monotonic()))
        assert np.all(np.abs(driver.read().velocities) > 0.5)
        driver.stop()  # controlled: no DriverError
        assert driver.state is Lifecycle.INACTIVE
        time.sleep(0.1)
        state = driver.read()
        driver.close()
    assert np.all(state.velocities == 0.0) and "enabled" not in state.flags


def test_unplugged_card_gives_clear_error_quickly(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    emulator.unplug()
    t0 = time.monotonic()
    with pytest.raises(DeviceDisconnected, match="unplugged or port closed"):
        active.write(np.full(5, 0.01), TS)
    assert time.monotonic() - t0 < 1.0
    assert active.state is Lifecycle.ERROR
    active.emergency_stop()  # never raises, even without a card
    active.close()


def test_silent_card_times_out_with_a_bounded_wait(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    emulator.set_silent(True)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"did not answer MOVE \(seq \d+\) after 4 tries of 50 ms"):
        active.write(np.full(5, 0.01), TS)
    assert time.monotonic() - t0 < 4 * 2 * 0.05 + 0.5


@pytest.mark.parametrize("n_axes", [3, 7])
def test_card_with_other_axis_count_is_refused(arm_entry: dict[str, Any], n_axes: int) -> None:
    # MOVE carries one count per card axis: a card with spare axes would NAK every MOVE
    with PulseCardEmulator(n_axes=n_axes) as emu:
        driver = make_driver(arm_entry, emu.device_path)
        gripper = " and a gripper (6 axes)" if "gripper" in arm_entry else " and no gripper"
        with pytest.raises(ProtocolError, match=re.escape(f"card has {n_axes} axes, config names 5 joints{gripper}")):
            driver.configure()
        assert driver.state is Lifecycle.ERROR
        driver.close()


def test_planned_runs_ahead_of_positions_on_a_real_time_card(arm_entry: dict[str, Any]) -> None:
    """A queueing card reports where its accepted motion ends; without a queue, planned == positions."""
    with PulseCardEmulator(n_axes=AXES, mode="realtime") as emu:
        driver = _driver(arm_entry, emu.device_path)
        driver.configure()
        driver.enable()
        goal = np.radians([5.0, 0, 0, 0, 0])
        t0, ahead = time.monotonic(), []
        for k in range(1, 31):
            driver.write(goal * min(k, 20) / 20, TS)
            state = driver.read()
            ahead.append(state.planned[0] - state.positions[0])
            time.sleep(max(0.0, t0 + k * TS - time.monotonic()))
        time.sleep(0.1)
        rest = driver.read()
        driver.close()
    step = np.radians(5.0) / 20
    assert max(ahead) > 0.5 * step  # while moving, a segment or more is still queued
    assert np.array_equal(rest.planned, rest.positions)  # at rest the queue is empty
    with PulseCardEmulator(n_axes=AXES, mode="lockstep") as emu:
        driver = _driver(arm_entry, emu.device_path)
        driver.configure()
        driver.enable()
        driver.write(goal, TS * 20)
        state = driver.read()
        driver.close()
    assert np.array_equal(state.planned, state.positions)


@pytest.mark.parametrize(
    ("reply", "error", "message"),
    [
        (lambda seq, cmd, p: encode_frame(seq, cmd | 0x80, b"short"), ProtocolError, "bad IDENTIFY reply"),
        (lambda seq, cmd, p: encode_frame(seq, 0x99, b""), ProtocolError, "reply code 0x99 to IDENTIFY"),
        (lambda seq, cmd, p: encode_frame(seq, 0x7F, bytes([cmd, 1])), ProtocolError,
         "refused IDENTIFY: UNKNOWN_COMMAND"),
        (lambda seq, cmd, p: encode_frame(seq, 0x7F, b"\x01"), ProtocolError, "malformed NAK"),
        (lambda seq, cmd, p: encode_frame((seq + 1) & 0xFF, cmd | 0x80, b""), DeviceTimeout, "did not answer"),
        (lambda seq, cmd, p: b"\x7e\xff" + bytes(40), DeviceTimeout, "did not answer IDENTIFY"),
    ],
    ids=["short-payload", "wrong-code", "nak", "malformed-nak", "wrong-seq", "garbage"],
)
def test_protocol_failures_have_clear_errors(arm_entry: dict[str, Any], reply: Any, error: type,
                                             message: str) -> None:
    card = ScriptedCard(reply)
    try:
        fds = len(os.listdir("/proc/self/fd"))
        driver = make_driver({**arm_entry, "reply_timeout": 0.02, "retries": 1}, card.port.device_path)
        with pytest.raises(error, match=message):
            driver.open()
        assert driver.state is Lifecycle.ERROR
        assert len(os.listdir("/proc/self/fd")) == fds  # the failed open released the port
        driver.close()
    finally:
        card.close()


def test_spy_url_traces_the_frames(arm_entry: dict[str, Any], emulator: PulseCardEmulator, tmp_path) -> None:
    trace = tmp_path / "trace.txt"
    driver = make_driver(arm_entry, f"spy://{emulator.device_path}?file={trace}")
    driver.configure()
    driver.close()
    text = trace.read_text()
    assert "7E 02 01 01" in text.upper()  # IDENTIFY, seq 1


def test_same_commands_give_identical_runs(arm_entry: dict[str, Any]) -> None:
    def run() -> list[list[int]]:
        with PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=3) as emu:
            driver = _driver(arm_entry, emu.device_path)
            driver.configure()
            driver.enable()
            history = []
            for k in range(60):
                driver.write(np.radians([0.3 * k, -0.2 * k, 0.1 * k, 0.05 * k, 0.4 * k]), TS)
                driver.read()
                history.append([emu.card.axes[i].position for i in range(5)])
            driver.close()
            return history

    assert run() == run()


def test_realtime_card_follows_the_wall_clock(arm_entry: dict[str, Any]) -> None:
    with PulseCardEmulator(n_axes=AXES, mode="realtime") as emu:
        driver = _driver(arm_entry, emu.device_path)
        driver.configure()
        driver.enable()
        goal = np.radians([5.0, 0, 0, 0, 0])
        t0 = time.monotonic()
        for k in range(1, 41):  # a 25-period ramp, then hold: a late period only delays it
            driver.write(goal * min(k, 25) / 25, TS)
            time.sleep(max(0.0, t0 + k * TS - time.monotonic()))
        time.sleep(0.1)
        state = driver.read()
        assert state.positions[0] == pytest.approx(goal[0], abs=driver.joints[0].resolution * 3)
        assert state.stamp > 0.3
        driver.close()


def test_serial_exception_type_is_wrapped(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    emulator.unplug()
    try:
        active.read()
    except DeviceDisconnected as exc:
        assert isinstance(exc.__cause__, serial.SerialException | OSError)
    else:  # pragma: no cover - the read must fail
        pytest.fail("read after unplug did not fail")


def test_zero_declares_the_home_pose(active: PulseCardDriver, emulator: PulseCardEmulator) -> None:
    target = np.zeros(5)
    target[4] = 5 * active.joints[4].resolution
    _hold(active, target, 3)
    assert emulator.card.axes[4].position == 5
    active.disable()  # the card zeroes only stationary axes; disabled is stationary
    active.zero()
    assert [emulator.card.axes[i].position for i in range(5)] == [0] * 5
    assert np.all(active.read().positions == 0.0)


def test_home_offset_maps_counter_zero_to_the_home_angle(arm_entry: dict[str, Any],
                                                         emulator: PulseCardEmulator) -> None:
    driver = _driver(arm_entry, emulator.device_path, joints={"home": 0.5, "min_velocity": 0.0})
    driver.configure()
    driver.enable()
    assert np.all(driver.read().positions == 0.5)
    goal = np.full(5, 0.5 + 40 * driver.joints[0].resolution)
    _hold(driver, goal, 10)
    assert [emulator.card.axes[i].position for i in range(5)] == [40] * 5
    state = driver.read()
    assert np.allclose(state.positions, goal, atol=1e-12)
    driver.close()


def _paced(driver: PulseCardDriver, targets: list[np.ndarray]) -> list[Any]:
    """One write and read per period on the wall clock; the states read."""
    t0, states = time.monotonic(), []
    for k, q in enumerate(targets, start=1):
        driver.write(q, TS)
        states.append(driver.read())
        time.sleep(max(0.0, t0 + k * TS - time.monotonic()))
    return states


@pytest.mark.parametrize("lost", ["replies", "requests"])
def test_an_unanswered_move_on_a_real_time_card_is_a_late_period_and_never_a_double_move(
        arm_entry: dict[str, Any], lost: str) -> None:
    """Every try of one period's MOVE lost (its replies: the card queued it; its requests: it never saw
    it): the period is late (counted, named, the last STATUS stands), the next period asks STATUS where
    the queue ends, and the arm ends exactly on the commanded steps, moved once."""
    with PulseCardEmulator(n_axes=AXES, mode="realtime") as emu:
        driver = _driver(arm_entry, emu.device_path)
        driver.configure()
        driver.enable()
        ramp = [np.radians([3.0, 0, 0, 0, 0]) * min(k, 10) / 10 for k in range(1, 16)]
        _paced(driver, ramp[:5])
        driver.take_link_events()
        before = driver.read()
        with emu.lock:
            (emu.faults.drop_next_tx if lost == "replies" else emu.faults.drop_next_rx)(20)
        start = time.monotonic()
        driver.write(ramp[5], TS)
        late = driver.read()
        spent = time.monotonic() - start
        with emu.lock:
            emu.faults.pending_drop_tx = emu.faults.pending_drop_rx = 0
        assert driver.link.late_periods == 1 and driver.state is Lifecycle.ACTIVE
        assert spent < TS, f"a late period took {spent * 1e3:.1f} ms, more than the period"
        assert late.stamp == before.stamp  # the last STATUS stands,
        assert late.planned[0] > before.planned[0]  # moved on by the unanswered MOVE, which most likely landed
        [event] = driver.take_link_events()
        assert "late period (1 in a row, budget 25): no answer to MOVE" in event, event
        _paced(driver, ramp[6:])
        time.sleep(0.15)
        rest = driver.read()
        driver.close()
    target = driver.step_targets(ramp[-1])
    assert np.array_equal(np.rint((rest.positions - driver._home) / driver._step_angle), target)
    assert driver.link.streak == 0


def test_a_real_time_card_is_never_sent_a_move_into_a_full_queue(arm_entry: dict[str, Any]) -> None:
    """A host that runs ahead of the card (here: writes back to back) finds the queue full: the MOVE is held
    back as a late period, never refused by the card with QUEUE_FULL."""
    with PulseCardEmulator(n_axes=AXES, mode="realtime", queue_capacity=3) as emu:
        driver = _driver(arm_entry, emu.device_path, late_budget=50)
        driver.configure()
        driver.enable()
        for k in range(8):
            driver.write(np.radians([0.2 * k, 0, 0, 0, 0]), TS)
            driver.read()
        events = driver.take_link_events()
        depth = driver.status.queue_depth if driver.status else -1
        driver.close()
    assert driver.link.late_periods >= 1 and depth <= 3, (driver.link_stats(), depth)
    assert any("card queue full (3 of 3 segments): MOVE held back" in e for e in events), events


def test_one_write_timeout_in_a_real_time_period_is_a_failed_try_two_in_a_row_the_port_gone(
        arm_entry: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    """pyserial reports a write timeout when the host was not scheduled for longer than the write timeout
    (tests/test_serial_port.py: the bytes may well have gone). In a per-period exchange one is that try's
    failure; a second in a row is the port gone. (The port's write is made to time out: the only stand-in
    here, the pty and the card are real.)"""
    with PulseCardEmulator(n_axes=AXES, mode="realtime") as emu:
        driver = _driver(arm_entry, emu.device_path)
        driver.configure()
        driver.enable()
        port = driver._port
        assert port is not None
        real_write, timeouts = port.write, [1]

        def write(data: bytes) -> int | None:
            if timeouts[0] > 0:
                timeouts[0] -= 1
                real_write(data)  # the bytes go out; pyserial's clock says they did not in time
                raise serial.SerialTimeoutException("Write timeout")
            return real_write(data)

        monkeypatch.setattr(port, "write", write)
        _paced(driver, [np.radians([0.5, 0, 0, 0, 0])] * 3)
        assert driver.state is Lifecycle.ACTIVE and timeouts == [0]
        timeouts[0] = 2
        with pytest.raises(DeviceDisconnected, match="Write timeout"):
            for _ in range(3):
                driver.write(np.radians([0.5, 0, 0, 0, 0]), TS)
                driver.read()
        driver.close()


# --- how the port is read and written: one os.read / os.write where pyserial's own would do ------------


def _states(arm_entry: dict[str, Any], serve: str) -> tuple[bool, list[tuple]]:
    """A lockstep card served `serve` ("inline": by its lockstep:// URL; "thread": on its pty path; "spy": the
    same through spy://, whose read is its own); whether the driver read the port off its fd, and every state."""
    with PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=3) as emu:
        if serve == "inline":
            emu.stop()
        source = PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=3).start_inline() if serve == "inline" else emu
        device = {"inline": source.inline_url, "thread": source.device_path,
                  "spy": f"spy://{source.device_path}?file=/dev/null"}[serve]
        driver = _driver(arm_entry, device)
        try:
            driver.configure()
            driver.enable()
            states = []
            for k in range(40):
                driver.write(np.radians([0.3 * k, -0.2 * k, 0.1 * k, 0.05 * k, 0.4 * k]), TS,
                             gripper=1.0 if k < 20 else 0.0)
                s = driver.read()
                states.append((s.stamp, s.positions.tobytes(), s.planned.tobytes(), s.velocities.tobytes(),
                               s.residual.tobytes(), s.flags, s.faults, s.gripper))
            return driver._fd_reads, states
        finally:
            driver.close()
            source.stop()


def test_reading_the_fd_and_reading_through_pyserial_give_the_same_run(arm_entry: dict[str, Any]) -> None:
    """A POSIX port whose read is pyserial's (a pty path, a lockstep:// URL) is read off its fd: one os.read of
    what has come, a select only when nothing has; spy:// keeps its own read. All three give the same run."""
    inline, thread, spy = (_states(arm_entry, serve) for serve in ("inline", "thread", "spy"))
    assert (inline[0], thread[0], spy[0]) == (True, True, False)
    assert inline[1] == thread[1] == spy[1]


def test_a_read_that_brings_nothing_after_select_said_ready_is_the_port_gone(
        active: PulseCardDriver, monkeypatch: pytest.MonkeyPatch) -> None:
    """pyserial's rule for a hung-up tty (ready, yet no bytes), kept by the driver's own read: DeviceDisconnected,
    at once; an empty read with select not ready is only "nothing yet" (the card's reply then comes)."""
    import drivers.pulse_card.driver as module

    real_os, calls = module.os, []

    class _HungUp:  # the driver's os and select, for a tty that hung up
        def __getattr__(self, name: str) -> Any:
            return getattr(real_os, name)

        @staticmethod
        def read(fd: int, n: int) -> bytes:
            return b""

        @staticmethod
        def select(r: list, w: list, x: list, timeout: float) -> tuple[list, list, list]:
            calls.append(timeout)
            return list(r), [], []

    assert active._fd_reads
    active.write(np.full(5, 0.01), TS)  # the real os and select, the real card
    active.read()
    monkeypatch.setattr(module, "os", _HungUp())
    monkeypatch.setattr(module, "select", _HungUp)
    t0 = time.monotonic()
    with pytest.raises(DeviceDisconnected, match="readiness to read but returned no data"):
        active.write(np.full(5, 0.02), TS)
    assert time.monotonic() - t0 < 0.5 and len(calls) == 1 and active.state is Lifecycle.ERROR


def test_a_lockstep_write_the_pty_does_not_take_at_once_is_finished_by_pyserial(
        arm_entry: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    """The lockstep:// port writes with one os.write; what that does not take goes through pyserial's write, and
    the card answers every byte written."""
    import sim_backends.serial_handlers.protocol_lockstep as lockstep

    real_os = lockstep.os
    short = [0]

    class _ShortWrites:
        def __getattr__(self, name: str) -> Any:
            return getattr(real_os, name)

        def write(self, fd: int, data: bytes) -> int:
            short[0] += 1
            return real_os.write(fd, bytes(data)[:5])  # five bytes: pyserial's write sends the rest

    def run(short_writes: bool) -> list[bytes]:
        emu = PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=3).start_inline()
        driver = _driver(arm_entry, emu.inline_url)
        try:
            driver.configure()
            driver.enable()
            if short_writes:
                monkeypatch.setattr(lockstep, "os", _ShortWrites())
            states = []
            for k in range(5):
                driver.write(np.radians([0.3 * k, 0, 0, 0, 0]), TS)
                states.append(driver.read().planned.tobytes())
            monkeypatch.undo()
            assert driver.counters.retransmits == 0 and driver.state is Lifecycle.ACTIVE
            return states
        finally:
            driver.close()
            emu.stop()

    assert run(short_writes=True) == run(short_writes=False)
    assert short[0] == 5


def test_the_per_joint_float_arithmetic_is_numpys(arm_entry: dict[str, Any]) -> None:
    """write and read do their per-joint step arithmetic on Python floats: bit for bit numpy's element-wise
    formulas (round half to even; home + steps x step angle; the residual), for targets anywhere in the limits,
    on the half-step boundaries included."""
    rng = np.random.default_rng(5)
    emu = PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=3).start_inline()
    driver = _driver(arm_entry, emu.inline_url, joints={"home": 0.1234567})  # a home off 0: every term counts
    try:
        driver.configure()
        driver.enable()
        home, step = driver._home, driver._step_angle
        lower = np.array([j.lower for j in driver.joints])
        upper = np.array([j.upper for j in driver.joints])
        for k in range(200):
            q = rng.uniform(lower, upper) * (0.02 if k % 2 else 1.0)
            if k % 5 == 0:  # exactly half a step off a step: round half to even decides
                q = np.clip(home + (np.floor((q - home) / step) + 0.5) * step, lower, upper)
            driver.write(q, TS)
            state = driver.read()
            want_residual = q - (home + driver.step_targets(q) * step)
            assert state.residual.tobytes() == want_residual.tobytes()
            axes = driver.status.axes[: len(driver.joints)]
            assert state.positions.tobytes() == (home + np.array([a.position for a in axes]) * step).tobytes()
            assert state.planned.tobytes() == (home + np.array([a.planned for a in axes], dtype=np.int64)
                                               * step).tobytes()
            assert state.velocities.tobytes() == (np.array([a.rate for a in axes]) * step).tobytes()
    finally:
        driver.close()
        emu.stop()


def test_the_period_frame_and_state_are_the_straightforward_ones(arm_entry: dict[str, Any]) -> None:
    """A period's MOVE frame is `encode_frame(seq, MOVE, encode_move(...))` of the straightforward counts (numpy's
    step targets less `planned`, the gripper's `steps_toward` its `config.gripper.target_steps`), and read()'s
    gripper closure is `config.gripper.closure` of the card's counter: for varied joint and gripper targets."""
    from drivers.pulse_card.profile import steps_toward
    from drivers.pulse_card.wire import Command, encode_move

    rng = np.random.default_rng(8)
    emu = PulseCardEmulator(n_axes=AXES, mode="lockstep", seed=3).start_inline()
    driver = _driver(arm_entry, emu.inline_url)
    try:
        driver.configure()
        driver.enable()
        port = driver._port
        assert port is not None
        sent: list[bytes] = []
        real_write = port.write

        def spy(data: bytes) -> int | None:
            sent.append(bytes(data))
            return real_write(data)

        port.write = spy  # type: ignore[method-assign]
        lower = np.array([j.lower for j in driver.joints])
        upper = np.array([j.upper for j in driver.joints])
        gripper = driver.config.gripper
        assert gripper is not None and driver._gripper_axis is not None
        n = len(driver.joints)
        target = 0.0
        for k in range(150):
            q = rng.uniform(lower, upper) * (0.01 if k % 3 else 0.2)
            target = float(rng.uniform(0, 1)) if k % 10 == 0 else target
            status, rate = driver.status, driver._gripper_rate
            assert status is not None
            counts = (driver.step_targets(q) - [a.planned for a in status.axes[:n]]).tolist()
            counts.append(steps_toward(gripper.target_steps(target) - status.axes[n].planned, rate,
                                       driver._gripper_axis, round(TS * 1e6)))
            sent.clear()
            driver.write(q, TS, gripper=target)
            assert sent == [encode_frame(driver._seq, Command.MOVE, encode_move(round(TS * 1e6), counts))]
            state = driver.read()
            status = driver.status
            assert status is not None
            assert state.gripper == gripper.closure(status.axes[n].position)
            assert state.faults == driver._fault_names(status) == ()
    finally:
        driver.close()
        emu.stop()
