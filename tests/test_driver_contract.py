"""The `drivers.ArmDriver` contract, one suite run against every built-in driver and its emulated arm.

As python-can's back-to-back tests run one suite against every bus interface, each test here runs
once per bench file in `BENCH_FILES`: the bench file's driver against the emulated arm of the same
name, reached only through the real transport (a pseudo-terminal), in lockstep. Nothing here names
a device kind: a new arm joins by adding its bench file to `BENCH_FILES`. Tolerances come from the
driver's own `JointSpec` (resolution, min_velocity, max_velocity, limits), faults from the arm's
own `FAULTS`, and ground truth from the emulated arm (`true_joint_angles`, `true_gripper_closure`).
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from drivers import (
    ArmDriver,
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    DriverError,
    JointState,
    Lifecycle,
    LifecycleError,
    NoGripper,
    TargetOutOfLimits,
    make_driver,
)
from hil.emulated.arm import default_driver_entry, emulated_arm
from sim_backends.emulated_arm import EmulatedArm, EmulatorOptions, make_emulated_arm

#: The bench files whose driver and emulated arm the contract is run against (the only place
#: that knows which arms exist).
BENCH_FILES = ["pulse_card_5dof.toml", "dynamixel_5dof.toml", "can_5dof.toml"]

TS = 0.02  # control period [s]
LOST_DEVICE_BOUND_S = 3.0  # a lost device is a named error within this [s] (its late budget spent first)
SETTLE_S = 0.5  # the JointSpec has no acceleration: this much more than twice the full-speed time [s]
GRIPPER_PERIODS = 50  # a full jaw stroke (the contract has no gripper speed) within this many periods
GRIPPER_TOLERANCE = 0.01  # closure (dimensionless) of "open" and "closed", and of read() against the jaw
FAULT_PERIODS = 25  # an injected device fault is noticed within this many periods of motion


def _faults_of(bench_file: str) -> tuple[str, ...]:
    """The faults the bench file's emulated arm can inject (built, never started)."""
    arm = make_emulated_arm(default_driver_entry(bench_file), EmulatorOptions(mode="lockstep", period_s=TS))
    try:
        return arm.FAULTS
    finally:
        arm.stop()


FAULT_CASES = [(bench_file, fault) for bench_file in BENCH_FILES for fault in _faults_of(bench_file)]


# --- fixtures ------------------------------------------------------------------------------------------
@pytest.fixture(params=BENCH_FILES)
def bench_file(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def entry(bench_file: str) -> dict[str, Any]:
    """The bench file's [driver] table (a fresh copy per test)."""
    return default_driver_entry(bench_file)


@pytest.fixture
def bench(entry: dict[str, Any]) -> Iterator[tuple[EmulatedArm, ArmDriver]]:
    """The emulated arm and its driver, configured and ACTIVE, in lockstep."""
    with emulated_arm(entry, mode="lockstep", period_s=TS, enable=True) as (arm, driver):
        yield arm, driver


@pytest.fixture
def started_arm(entry: dict[str, Any]) -> Iterator[EmulatedArm]:
    """The emulated arm served on its transport, with no driver yet."""
    with make_emulated_arm(entry, EmulatorOptions(mode="lockstep", period_s=TS)) as arm:
        yield arm


# --- helpers -------------------------------------------------------------------------------------------
def _resolution(driver: ArmDriver) -> np.ndarray:
    return np.array([j.resolution for j in driver.joints])


def _settled_tolerance(driver: ArmDriver) -> np.ndarray:
    """How far from a target on its resolution grid a joint may come to rest [rad]: one resolution
    step, or the last move that a start rate truncates (under min_velocity for one period)."""
    return np.array([max(j.resolution, j.slowest_speed(TS) * TS) for j in driver.joints]) + 1e-12


def _speed_tolerance(driver: ArmDriver) -> np.ndarray:
    """The fastest speed a joint may report [rad/s]: max_velocity, plus one resolution step per period."""
    return np.array([j.max_velocity + j.resolution / TS for j in driver.joints])


def _directions(driver: ArmDriver, q: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Alternating +1/-1 per joint, flipped where that way leaves less than `distance` before the limit."""
    signs = np.array([1.0 if i % 2 == 0 else -1.0 for i in range(len(driver.joints))])
    for i, joint in enumerate(driver.joints):
        if not joint.contains(q[i] + signs[i] * distance[i]):
            signs[i] = -signs[i]
    return signs


def _goal(driver: ArmDriver, q: np.ndarray, fraction: float = 0.1) -> np.ndarray:
    """A reachable target: every joint `fraction` of its half range away from `q`, on its resolution grid."""
    half_range = np.array([(j.upper - j.lower) / 2 for j in driver.joints])
    distance = fraction * half_range
    res = _resolution(driver)
    return q + _directions(driver, q, distance) * np.rint(distance / res) * res


def _ramp(driver: ArmDriver, periods: int, fraction: float = 0.5) -> JointState:
    """Move every joint at `fraction` of its max_velocity for `periods` periods; the last reading."""
    q0 = driver.read().positions
    speed = fraction * np.array([j.max_velocity for j in driver.joints])
    signs = _directions(driver, q0, speed * TS * periods)
    state = driver.read()
    for k in range(1, periods + 1):
        driver.write(q0 + signs * speed * TS * k, TS)
        state = driver.read()
    return state


def _names(text: str, name: str) -> bool:
    """True when `text` names `name` as a whole word (a joint name, not part of another)."""
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", text) is not None


def _assert_names_device(error: DriverError, arm: EmulatedArm) -> None:
    assert error.device == arm.device and arm.device in str(error), f"{error!r} does not name {arm.device}"


def _refused(driver: ArmDriver, arm: EmulatedArm, action: Callable[[], Any]) -> None:
    """`action` is refused with a LifecycleError naming the device, and the state does not change."""
    before = driver.state
    with pytest.raises(LifecycleError) as err:
        action()
    _assert_names_device(err.value, arm)
    assert driver.state is before


def _operations(driver: ArmDriver) -> dict[str, Callable[[], Any]]:
    n = len(driver.joints)
    return {
        "open": driver.open,
        "configure": driver.configure,
        "enable": driver.enable,
        "disable": driver.disable,
        "stop": driver.stop,
        "recover": driver.recover,
        "write": lambda: driver.write(np.zeros(n), TS),
        "read": driver.read,
    }


#: the operations each lifecycle state refuses (drivers/base.py's state machine)
REFUSED = {
    Lifecycle.UNCONFIGURED: ("enable", "disable", "stop", "recover", "write", "read"),
    Lifecycle.INACTIVE: ("open", "configure", "disable", "stop", "recover", "write"),
    Lifecycle.ACTIVE: ("open", "configure", "enable", "recover"),
    Lifecycle.ERROR: ("open", "configure", "enable", "disable", "stop", "write"),
    Lifecycle.CLOSED: ("open", "configure", "enable", "disable", "stop", "recover", "write", "read"),
}


def _assert_refuses_per_state(driver: ArmDriver, arm: EmulatedArm) -> None:
    """Every operation the current state does not allow is refused, naming the device, sending nothing."""
    sent = _sent(arm)
    ops = _operations(driver)
    for name in REFUSED[driver.state]:
        _refused(driver, arm, ops[name])
    assert _sent(arm) == sent, f"a refused operation in state {driver.state.value} reached the device"


def _assert_still(arm: EmulatedArm, driver: ArmDriver, reads: int = 3) -> None:
    """The arm does not move: its true joint angles stay the same across reads and a pause."""
    before = arm.true_joint_angles()
    for _ in range(reads):
        driver.read()
    time.sleep(0.05)
    driver.read()
    np.testing.assert_array_equal(arm.true_joint_angles(), before)


def _sent(arm: EmulatedArm) -> dict[str, float]:
    """The arm's counters once they stop changing: a packet that gets no reply (a broadcast, a sync
    write) may still be on its way into the emulator when the driver's call returns. Counters the arm
    declares background (`BACKGROUND_STATS`: a master's own heartbeat) are left out."""

    def stats() -> dict[str, float]:
        return {k: v for k, v in arm.stats().items() if k not in arm.BACKGROUND_STATS}

    deadline = time.monotonic() + 0.5
    last = stats()
    while time.monotonic() < deadline:
        time.sleep(0.01)
        now = stats()
        if now == last:
            return now
        last = now
    return last


def _fd_count() -> int:
    return len(os.listdir("/proc/self/fd"))


# --- 1. lifecycle --------------------------------------------------------------------------------------
def test_lifecycle_states_in_order_and_wrong_state_operations_refused(started_arm: EmulatedArm,
                                                                      entry: dict[str, Any]) -> None:
    arm = started_arm
    driver = make_driver(entry, arm.device)
    try:
        assert driver.state is Lifecycle.UNCONFIGURED and driver.device == arm.device
        _assert_refuses_per_state(driver, arm)
        driver.open()
        assert driver.state is Lifecycle.UNCONFIGURED
        driver.open()  # connected already: a no-op
        _assert_refuses_per_state(driver, arm)
        driver.configure()
        assert driver.state is Lifecycle.INACTIVE
        _assert_refuses_per_state(driver, arm)
        driver.read()  # state is readable once configured
        driver.enable()
        assert driver.state is Lifecycle.ACTIVE
        _assert_refuses_per_state(driver, arm)
        driver.write(driver.read().positions, TS)
        driver.disable()
        assert driver.state is Lifecycle.INACTIVE
        driver.enable()
        assert driver.state is Lifecycle.ACTIVE
        driver.stop()
        assert driver.state is Lifecycle.INACTIVE
        driver.emergency_stop()  # from INACTIVE too
        assert driver.state is Lifecycle.ERROR
        _assert_refuses_per_state(driver, arm)
        driver.read()  # an arm in ERROR is still readable
        driver.recover()
        assert driver.state is Lifecycle.INACTIVE
        driver.enable()
        assert driver.state is Lifecycle.ACTIVE
        driver.write(driver.read().positions, TS)
        assert driver.read().faults == ()
    finally:
        driver.close()
    assert driver.state is Lifecycle.CLOSED
    _assert_refuses_per_state(driver, arm)
    driver.close()  # idempotent
    driver.emergency_stop()  # never raises, and a closed driver stays closed
    assert driver.state is Lifecycle.CLOSED


def test_context_manager_closes_and_releases_the_device(started_arm: EmulatedArm, entry: dict[str, Any]) -> None:
    arm = started_arm
    fds = _fd_count()
    with make_driver(entry, arm.device) as driver:
        driver.configure()
        driver.enable()
        driver.write(driver.read().positions, TS)
    assert driver.state is Lifecycle.CLOSED
    assert _fd_count() == fds, "the closed driver kept a file descriptor open"
    with pytest.raises(RuntimeError, match="boom"), make_driver(entry, arm.device) as failing:
        failing.configure()
        failing.enable()
        raise RuntimeError("boom")
    assert failing.state is Lifecycle.CLOSED
    assert _fd_count() == fds
    # the device is free again: a new driver takes it over from where the arm is
    with make_driver(entry, arm.device) as again:
        again.configure()
        again.enable()
        state = again.read()
        np.testing.assert_array_less(np.abs(state.positions - arm.true_joint_angles()), _resolution(again) + 1e-12)


# --- 2. joints -----------------------------------------------------------------------------------------
def test_joints_come_from_the_bench_file_in_si_units(bench: tuple[EmulatedArm, ArmDriver],
                                                     entry: dict[str, Any]) -> None:
    arm, driver = bench
    tables = entry["joints"]
    assert driver.joint_names == tuple(t["name"] for t in tables) == arm.joint_names
    assert tuple(j.name for j in driver.joints) == driver.joint_names
    for joint, table in zip(driver.joints, tables, strict=True):
        for key in ("lower", "upper", "max_velocity", "min_velocity"):
            if key in table:
                assert getattr(joint, key) == pytest.approx(float(table[key])), f"{joint.name}.{key}"
        # radians and rad/s: limits within a turn or two, a resolution far finer than the range
        assert -2 * math.tau <= joint.lower < joint.upper <= 2 * math.tau, joint
        assert 0 < joint.resolution <= (joint.upper - joint.lower) / 100, joint
        assert 0 <= joint.min_velocity < joint.max_velocity, joint
    state = driver.read()
    n = len(driver.joints)
    assert state.positions.shape == state.velocities.shape == state.planned.shape == (n,)
    np.testing.assert_array_less(np.abs(state.positions - arm.true_joint_angles()), _resolution(driver) + 1e-12)


def test_a_reachable_target_is_reached_within_the_resolution(bench: tuple[EmulatedArm, ArmDriver]) -> None:
    arm, driver = bench
    res = _resolution(driver)
    tolerance = _settled_tolerance(driver)
    q0 = driver.read().positions
    goal = _goal(driver, q0)
    full_speed_s = max(abs(g - q) / j.max_velocity for g, q, j in zip(goal, q0, driver.joints, strict=True))
    bound = math.ceil((2 * full_speed_s + SETTLE_S) / TS)
    states: list[JointState] = []
    for _ in range(bound):
        start = time.monotonic()
        driver.write(goal, TS)
        state = driver.read()
        assert start <= state.host_time <= time.monotonic(), "host_time is not when the state arrived"
        states.append(state)
        if np.all(np.abs(state.positions - goal) <= tolerance) and not state.velocities.any():
            break
    state = states[-1]
    np.testing.assert_array_less(np.abs(state.positions - goal), tolerance,
                                 err_msg=f"target not reached within {bound} periods")
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - state.positions), res + 1e-12,
                                 err_msg="the reading is not where the arm really is")
    np.testing.assert_array_less(np.abs(state.residual), res / 2 + 1e-12)
    # at rest (the bench's stationarity test, exactly): no speed, and in lockstep the accepted motion
    # has ended where the joints are
    np.testing.assert_array_equal(state.velocities, np.zeros(len(goal)), err_msg="still moving at the target")
    if arm.mode == "lockstep":
        np.testing.assert_array_equal(state.planned, state.positions)
    # on the way: each joint reported moving toward the goal, never beyond its max_velocity
    velocities = np.array([s.velocities for s in states])
    assert np.all(np.any(np.sign(velocities) == np.sign(goal - q0), axis=0)), "a joint never reported motion"
    assert np.all(np.abs(velocities) <= _speed_tolerance(driver)), "a joint reported more than its max_velocity"
    # the device clock runs on: one period per period in lockstep
    stamps = np.array([s.stamp for s in states])
    assert np.all(np.isfinite(stamps)) and np.all(np.diff(stamps) > 0), "the device stamp did not advance"
    if arm.mode == "lockstep" and len(states) > 1:
        assert stamps[-1] - stamps[0] == pytest.approx((len(states) - 1) * TS, abs=TS)


# --- 3. limits -----------------------------------------------------------------------------------------
def test_targets_outside_limits_not_finite_or_misshapen_are_refused_and_nothing_moves(
        bench: tuple[EmulatedArm, ArmDriver]) -> None:
    arm, driver = bench
    q = driver.read().positions
    truth, sent = arm.true_joint_angles(), _sent(arm)
    for i, joint in enumerate(driver.joints):
        for bad in (joint.upper + 10 * joint.resolution, joint.lower - 10 * joint.resolution,
                    math.nan, math.inf, -math.inf):
            target = q.copy()
            target[i] = bad
            with pytest.raises(TargetOutOfLimits) as err:
                driver.write(target, TS)
            _assert_names_device(err.value, arm)
            assert _names(err.value.cause, joint.name), f"{err.value} does not name joint {joint.name}"
            others = [j.name for j in driver.joints if j.name != joint.name and not _names(joint.name, j.name)]
            assert not any(_names(err.value.cause, name) for name in others), err.value
    n = len(driver.joints)
    for shape in (np.zeros(n - 1), np.zeros(n + 1), np.zeros((n, 1)), np.zeros(0), 0.0):
        with pytest.raises(TargetOutOfLimits) as err:
            driver.write(shape, TS)
        _assert_names_device(err.value, arm)
    for period in (0.0, -TS, math.nan, math.inf):
        with pytest.raises(TargetOutOfLimits):
            driver.write(q, period)
    assert driver.state is Lifecycle.ACTIVE
    assert _sent(arm) == sent, "a refused target reached the device"
    np.testing.assert_array_equal(arm.true_joint_angles(), truth)
    # the driver goes on as if nothing happened, and the limits themselves are allowed (inclusive)
    driver.write(q, TS)
    driver.read()
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - truth), _resolution(driver) + 1e-12)
    driver.write(np.array([j.upper for j in driver.joints]), TS)
    driver.write(driver.read().planned, TS)
    driver.write(np.array([j.lower for j in driver.joints]), TS)
    assert driver.state is Lifecycle.ACTIVE


# --- 4. gripper ----------------------------------------------------------------------------------------
def _jaw_to(arm: EmulatedArm, driver: ArmDriver, q: np.ndarray, closure: float) -> JointState:
    state = driver.read()
    for k in range(GRIPPER_PERIODS):
        driver.write(q, TS, gripper=closure if k == 0 else None)  # one target, then None keeps it
        state = driver.read()
        jaw = arm.true_gripper_closure()
        if jaw is not None and abs(jaw - closure) <= GRIPPER_TOLERANCE:
            break
    return state


def test_gripper_open_and_close_move_the_jaw(bench: tuple[EmulatedArm, ArmDriver]) -> None:
    arm, driver = bench
    q = driver.read().positions
    if not driver.has_gripper:
        assert driver.read().gripper is None and arm.true_gripper_closure() is None
        with pytest.raises(NoGripper) as err:
            driver.write(q, TS, gripper=1.0)
        _assert_names_device(err.value, arm)
        return
    truth = arm.true_joint_angles()
    for closure in (1.0, 0.0, 1.0):
        state = _jaw_to(arm, driver, q, closure)
        jaw = arm.true_gripper_closure()
        assert jaw is not None and jaw == pytest.approx(closure, abs=GRIPPER_TOLERANCE), \
            f"jaw at {jaw} after {GRIPPER_PERIODS} periods toward {closure}"
        assert state.gripper is not None and state.gripper == pytest.approx(jaw, abs=GRIPPER_TOLERANCE)
        for _ in range(5):  # None keeps the last target
            driver.write(q, TS)
        assert driver.read().gripper == pytest.approx(closure, abs=GRIPPER_TOLERANCE)
    # the jaw moved, the joints did not
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - truth), _resolution(driver) + 1e-12)


def test_gripper_target_outside_zero_one_is_refused(bench: tuple[EmulatedArm, ArmDriver]) -> None:
    arm, driver = bench
    if not driver.has_gripper:
        pytest.skip("this arm has no gripper (test_gripper_open_and_close_move_the_jaw checks NoGripper)")
    q = driver.read().positions
    jaw, sent = arm.true_gripper_closure(), _sent(arm)
    for bad in (-0.01, 1.01, -1.0, 2.0, math.nan, math.inf, True, "closed"):
        with pytest.raises(TargetOutOfLimits) as err:
            driver.write(q, TS, gripper=bad)  # type: ignore[arg-type]
        _assert_names_device(err.value, arm)
    assert driver.state is Lifecycle.ACTIVE and _sent(arm) == sent and arm.true_gripper_closure() == jaw
    for good in (0, 1, 0.0, 1.0, np.float64(0.5)):  # the ends are allowed, and numpy numbers too
        driver.write(q, TS, gripper=good)
    assert driver.state is Lifecycle.ACTIVE


# --- 5. stop -------------------------------------------------------------------------------------------
def test_stop_brings_a_moving_arm_to_rest_and_leaves_it_inactive(bench: tuple[EmulatedArm, ArmDriver]) -> None:
    arm, driver = bench
    moving = _ramp(driver, periods=10)
    assert np.all(moving.velocities != 0), "the arm was not moving before the stop"
    driver.stop()
    assert driver.state is Lifecycle.INACTIVE
    state = driver.read()
    np.testing.assert_array_equal(state.velocities, np.zeros(len(state.velocities)), err_msg="moving after stop()")
    if arm.mode == "lockstep":
        np.testing.assert_array_equal(state.planned, state.positions)
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - state.positions), _resolution(driver) + 1e-12)
    _assert_still(arm, driver)
    _refused(driver, arm, lambda: driver.write(state.positions, TS))
    # enabled again, it holds where it stopped
    truth = arm.true_joint_angles()
    driver.enable()
    for _ in range(5):
        driver.write(driver.read().positions, TS)
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - truth), _resolution(driver) + 1e-12)


def test_emergency_stop_from_active_and_from_error_cuts_motion(bench: tuple[EmulatedArm, ArmDriver]) -> None:
    arm, driver = bench
    moving = _ramp(driver, periods=10)
    assert np.all(moving.velocities != 0), "the arm was not moving before the emergency stop"
    driver.emergency_stop()
    assert driver.state is Lifecycle.ERROR
    _assert_still(arm, driver)
    _refused(driver, arm, lambda: driver.write(moving.positions, TS))
    driver.emergency_stop()  # from ERROR: never raises, stays in ERROR
    assert driver.state is Lifecycle.ERROR
    _assert_still(arm, driver)
    # an emergency stop of a healthy device is recoverable, and the arm holds where it was cut
    truth = arm.true_joint_angles()
    driver.recover()
    assert driver.state is Lifecycle.INACTIVE
    driver.enable()
    for _ in range(5):
        driver.write(driver.read().positions, TS)
    assert driver.read().faults == ()
    np.testing.assert_array_less(np.abs(arm.true_joint_angles() - truth), _resolution(driver) + 1e-12)


def test_emergency_stop_cuts_motion_on_the_wall_clock(entry: dict[str, Any]) -> None:
    """In lockstep an arm moves only when commanded, so "does not move afterwards" says little there;
    on the wall clock an arm heading for a far target keeps going unless the emergency stop cuts it."""
    with emulated_arm(entry, mode="realtime", period_s=TS, enable=True) as (arm, driver):
        res = _resolution(driver)
        q0 = driver.read().positions
        goal = _goal(driver, q0, fraction=0.2)  # a step: several periods away at full speed
        due = time.monotonic()
        state = driver.read()
        for _ in range(8):
            driver.write(goal, TS)
            state = driver.read()
            due += TS
            time.sleep(max(0.0, due - time.monotonic()))
        assert np.all(state.velocities != 0), "the arm was not moving before the emergency stop"
        assert np.all(np.abs(goal - state.positions) > 10 * res), "the arm was nearly there"
        for _ in range(2):  # from ACTIVE, then again from ERROR
            driver.emergency_stop()
            assert driver.state is Lifecycle.ERROR
            driver.read()  # answered after the emergency stop: a stop sent without a reply has landed
            cut = arm.true_joint_angles()
            time.sleep(5 * TS)
            np.testing.assert_array_less(np.abs(arm.true_joint_angles() - cut), res + 1e-12,
                                         err_msg="the arm moved after the emergency stop")


# --- 6. lost device ------------------------------------------------------------------------------------
@pytest.mark.parametrize("operation", ["period", "read"])
def test_a_lost_device_is_a_named_error_within_a_bounded_time(bench: tuple[EmulatedArm, ArmDriver],
                                                              operation: str) -> None:
    """`period`: the unplug is noticed by write() or the read() after it; `read`: by a read() alone. A
    driver may first ride it out as late periods (a lost frame, drivers/link_health.py), at most its late
    budget of them: the named error comes within late_budget + 1 periods."""
    arm, driver = bench
    q = driver.read().positions
    driver.write(q, TS)
    driver.read()
    arm.unplug()
    start = time.monotonic()
    with pytest.raises(DriverError) as err:
        for _ in range(driver.link.budget + 1):
            if operation == "period":
                driver.write(q, TS)
            driver.read()
    elapsed = time.monotonic() - start
    assert isinstance(err.value, DeviceDisconnected | DeviceTimeout), f"{type(err.value).__name__}: {err.value}"
    _assert_names_device(err.value, arm)
    assert elapsed < LOST_DEVICE_BOUND_S, f"the lost device took {elapsed:.2f} s to notice"
    assert driver.state is Lifecycle.ERROR and driver.last_error is err.value
    for action in (driver.read, driver.recover):  # the device stays lost: named errors, no hang
        start = time.monotonic()
        with pytest.raises(DriverError) as again:
            action()
        assert not isinstance(again.value, LifecycleError), again.value
        _assert_names_device(again.value, arm)
        assert time.monotonic() - start < LOST_DEVICE_BOUND_S and driver.state is Lifecycle.ERROR
    _refused(driver, arm, lambda: driver.write(q, TS))
    start = time.monotonic()
    driver.emergency_stop()  # never raises, even without a device
    assert time.monotonic() - start < LOST_DEVICE_BOUND_S and driver.state is Lifecycle.ERROR
    driver.close()
    assert driver.state is Lifecycle.CLOSED and time.monotonic() - start < LOST_DEVICE_BOUND_S


# --- 7. device faults ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("bench_file", "fault"), FAULT_CASES)
def test_an_injected_device_fault_is_reported_naming_the_joint(bench: tuple[EmulatedArm, ArmDriver],
                                                               fault: str) -> None:
    """Every fault the arm offers, injected on a joint that is moving: a latched fault is reported
    (DeviceFault, or read().faults and ERROR) naming that joint and no other; a fault that latches
    nothing (a device that falls silent) is a DriverError naming the device. Either within a bound."""
    arm, driver = bench
    index = len(driver.joints) // 2  # not the first joint: a fault on "the device" would land there
    joint = driver.joints[index]
    q = driver.read().positions
    for _ in range(2):
        driver.write(q, TS)
        driver.read()
    direction = _directions(driver, q, np.full(len(q), joint.max_velocity * TS * FAULT_PERIODS))[index]
    arm.inject(fault, joint.name)
    if fault in arm.SURVIVABLE_FAULTS:  # a lost frame: a late period, counted and named, and the arm goes on
        driver.take_link_events()
        for _ in range(FAULT_PERIODS):
            q[index] += direction * 0.5 * joint.max_velocity * TS
            driver.write(q, TS)
            assert not driver.read().faults
        assert driver.state is Lifecycle.ACTIVE and driver.link.late_periods >= 1
        assert any(joint.name in line for line in driver.take_link_events())
        return
    start = time.monotonic()
    reported: tuple[str, ...] = ()
    error: DriverError | None = None
    for _ in range(FAULT_PERIODS):
        q[index] += direction * 0.5 * joint.max_velocity * TS
        try:
            driver.write(q, TS)
            reported = driver.read().faults
        except DriverError as exc:
            error = exc
            reported = exc.faults if isinstance(exc, DeviceFault) else ()
        if reported or error is not None:
            break
    elapsed = time.monotonic() - start
    assert reported or error is not None, f"fault {fault!r} on {joint.name} unnoticed for {FAULT_PERIODS} periods"
    assert elapsed < LOST_DEVICE_BOUND_S, f"fault {fault!r} took {elapsed:.2f} s to notice"
    assert driver.state is Lifecycle.ERROR
    if error is not None:
        _assert_names_device(error, arm)
    else:
        assert isinstance(driver.last_error, DeviceFault) and driver.last_error.faults == reported
    if reported:
        assert driver.read().faults == reported, "the fault did not stay latched"
        others = [j.name for j in driver.joints if j is not joint and not _names(joint.name, j.name)]
        assert not [f for f in reported if any(_names(f, name) for name in others)], \
            f"fault {fault!r} injected on {joint.name} reported as {reported}"
    else:
        assert isinstance(error, DeviceDisconnected | DeviceTimeout), f"{type(error).__name__}: {error}"
    # an emergency stop from this ERROR state: no exception, and the arm stays where it is
    driver.emergency_stop()
    assert driver.state is Lifecycle.ERROR
    truth = arm.true_joint_angles()
    time.sleep(0.05)
    np.testing.assert_array_equal(arm.true_joint_angles(), truth)
    if reported and fault not in arm.DEVICE_WIDE_FAULTS:  # a joint's fault is reported on that joint
        assert any(_names(f, joint.name) for f in reported), \
            f"fault {fault!r} injected on {joint.name} reported as {reported}, naming no joint"
