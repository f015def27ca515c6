"""The parallel-jaw gripper as a pulse-card axis: config, closure through the pty, limits, stops."""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from drivers import ConfigError, DeviceFault, Lifecycle, NoGripper, TargetOutOfLimits, make_driver
from drivers.pulse_card import PulseCardDriver
from drivers.pulse_card.profile import steps_toward
from hil.emulated.arm import emulated_arm
from sim_backends.pulse_card.arm import EmulatedPulseCardArm

TS = 0.02
GRIPPER_AXIS = 5  # right after the 5 joints
FULL_STROKE_PERIODS = 10  # upper bound for a full close or open of the built-in gripper (it takes 7)


@pytest.fixture
def arm(arm_entry: dict[str, Any]) -> Iterator[tuple[EmulatedPulseCardArm, PulseCardDriver]]:
    with emulated_arm(arm_entry) as (emulator, driver):
        yield emulator, driver


def _still(driver: PulseCardDriver) -> np.ndarray:
    return driver.read().positions.copy()


def _drive(driver: PulseCardDriver, gripper: float | None, periods: int) -> list[float]:
    """Hold the joints, command the gripper once, then keep writing; the measured closure per period."""
    q = _still(driver)
    closures = []
    for k in range(periods):
        driver.write(q, TS, gripper=gripper if k == 0 else None)
        closure = driver.read().gripper
        assert closure is not None
        closures.append(closure)
    return closures


# --- configuration ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("gripper", "message"),
    [
        ({"closed": 1.2}, r"gripper\.open: expected a value \(the key is required\), got nothing$"),
        ({"open": 0.0}, r"gripper\.closed: expected a value \(the key is required\), got nothing$"),
        ({"open": 0.5, "closed": 0.5}, r"gripper\.closed: expected a value other than open \(0.5\), got 0.5$"),
        ({"open": 0.0, "closed": 0.001}, r"gripper\.closed: expected a value at least one step \(0.00392699 rad\) "
                                         r"from open \(0.0\), got 0.001$"),
        ({"open": "wide", "closed": 1.2}, r"gripper\.open: expected a number, got 'wide'$"),
        ({"open": 0.0, "closed": 1.2, "microsteps": 3}, r"gripper\.microsteps: expected a power of two, got 3$"),
        ({"open": 0.0, "closed": 1.2, "max_velocity": 0.0}, r"gripper\.max_velocity: expected a value >= 1e-06, "
                                                            r"got 0.0$"),
        ({"open": 0.0, "closed": 1.2, "min_velocity": 20.0}, r"gripper\.min_velocity: expected a value <= "
                                                             r"max_velocity \(1.0\), got 20.0$"),
        ({"open": 0.0, "closed": 1.2, "gear_ratio": [1, 0]}, r"gripper\.gear_ratio: expected a positive number "
                                                             r"or \[num, den\], got \[1, 0\]$"),
        ("jaws", r"gripper: expected a table, got 'jaws'$"),
    ],
)
def test_bad_gripper_table_is_one_line_naming_the_key(arm_entry: dict[str, Any], gripper: Any,
                                                      message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        make_driver({**arm_entry, "gripper": gripper}, "/dev/ttyUSB9")
    assert "\n" not in str(info.value)


def test_gripper_counts_as_an_axis_and_takes_its_name(arm_entry: dict[str, Any]) -> None:
    eight = [dict(arm_entry["joints"][0], name=f"j{i}") for i in range(8)]
    with pytest.raises(ConfigError, match=r"joints: expected at most 7 joints besides the gripper \(the card drives "
                                          r"8 axes\), got 8$"):
        make_driver({**arm_entry, "joints": eight}, "/dev/ttyUSB9")
    named = copy.deepcopy(arm_entry)
    named["joints"][4]["name"] = "gripper"
    with pytest.raises(ConfigError, match=r"joints\[4\]\.name: expected a name other than 'gripper'"):
        make_driver(named, "/dev/ttyUSB9")


def test_built_in_gripper_maps_closure_onto_whole_steps(arm_entry: dict[str, Any]) -> None:
    driver = make_driver(arm_entry, "/dev/ttyUSB9")
    assert isinstance(driver, PulseCardDriver) and driver.has_gripper
    gripper = driver.config.gripper
    assert gripper is not None
    # 1600 steps per turn: open 0.0 rad is step 0, closed 1.2 rad rounds inward to step 305.
    assert (gripper.open_steps, gripper.closed_steps) == (0, 305)
    assert gripper.target_steps(0.0) == 0 and gripper.target_steps(1.0) == 305
    assert gripper.closure(0) == 0.0 and gripper.closure(305) == 1.0
    cfg = driver.config.axis_configs()[GRIPPER_AXIS]
    assert (cfg.axis, cfg.limit_min, cfg.limit_max) == (GRIPPER_AXIS, 0, 305)  # the card keeps the jaw in travel
    assert driver.config.axis_names[-1] == "gripper"


# --- the contract through the pty ------------------------------------------------------------------


def test_closure_round_trip_through_the_pty(arm: tuple[EmulatedPulseCardArm, PulseCardDriver]) -> None:
    emulator, driver = arm
    assert emulator.emulator.card.n_axes == 6 and driver.describe()["axes"][-1] == "gripper"
    assert driver.read().gripper == 0.0 and emulator.true_gripper_closure() == 0.0
    q0 = emulator.true_joint_angles()
    closing = _drive(driver, 1.0, FULL_STROKE_PERIODS)
    assert closing[-1] == 1.0 and closing.index(1.0) >= 3  # a stroke, not a jump
    assert np.all(np.diff(closing) >= 0.0)
    assert emulator.emulator.card.axes[GRIPPER_AXIS].encoder == driver.config.gripper.closed_steps  # type: ignore[union-attr]
    assert emulator.true_gripper_closure() == 1.0
    assert np.array_equal(emulator.true_joint_angles(), q0)  # the joints held still
    opening = _drive(driver, 0.0, FULL_STROKE_PERIODS)
    assert opening[-1] == 0.0 and emulator.true_gripper_closure() == 0.0
    half = _drive(driver, 0.5, FULL_STROKE_PERIODS)
    assert half[-1] == pytest.approx(0.5, abs=1 / 305)


def test_gripper_moves_within_its_rate_and_acceleration_limits(
        arm: tuple[EmulatedPulseCardArm, PulseCardDriver]) -> None:
    emulator, driver = arm
    cfg = driver.config.axis_configs()[GRIPPER_AXIS]
    period_us = round(TS * 1e6)
    q = _still(driver)
    positions = [emulator.emulator.card.axes[GRIPPER_AXIS].position]
    for k in range(FULL_STROKE_PERIODS):
        driver.write(q, TS, gripper=1.0 if k == 0 else None)
        state = driver.read()
        # The host plans within the card's rules: the card never had to cut or truncate a segment.
        assert not {"rate_limited", "accel_limited", "truncated"} & set(state.flags), state.flags
        positions.append(emulator.emulator.card.axes[GRIPPER_AXIS].position)
    counts = np.diff(positions)
    assert counts.max() <= cfg.max_rate * period_us // 1_000_000  # 12 rad/s: 61 steps per period
    rates = counts * 1_000_000 // period_us
    rises = np.diff(np.concatenate([[0], rates]))
    assert rises.max() <= cfg.min_rate + cfg.max_accel * period_us // 1_000_000
    assert all(c == 0 or c * 1_000_000 >= cfg.min_rate * period_us for c in counts)  # never under the start rate


@pytest.mark.parametrize("remaining", [1, 5, 6, 7, 11, 12, 13, 100, 305, -305, -17])
def test_step_plan_lands_exactly_where_it_can(arm_entry: dict[str, Any], remaining: int) -> None:
    driver = make_driver(arm_entry, "/dev/ttyUSB9")
    assert isinstance(driver, PulseCardDriver)
    cfg = driver.config.axis_configs()[GRIPPER_AXIS]
    n_min = math.ceil(cfg.min_rate * 0.02)  # 6 steps: shorter moves would be truncated by the card
    left, rate = remaining, 0
    for _ in range(50):
        count = steps_toward(left, rate, cfg, 20_000)
        assert count == 0 or abs(count) >= n_min
        left -= count
        rate = int(math.copysign(abs(count) * 50, count)) if count else 0
    assert left == (remaining if abs(remaining) < n_min else 0)


def test_out_of_range_gripper_target_is_refused_and_nothing_sent(arm: tuple[EmulatedPulseCardArm,
                                                                             PulseCardDriver]) -> None:
    emulator, driver = arm
    q = _still(driver)
    requests = driver.counters.requests
    for bad in (1.5, -0.01, math.nan, math.inf, True):
        with pytest.raises(TargetOutOfLimits, match="gripper target"):
            driver.write(q, TS, gripper=bad)  # type: ignore[arg-type]
    assert driver.counters.requests == requests
    assert driver.state is Lifecycle.ACTIVE
    _drive(driver, None, 3)  # the refused targets did not become the target: the jaw stays open
    assert emulator.emulator.card.axes[GRIPPER_AXIS].position == 0


def test_gripper_target_on_a_gripperless_arm_is_refused(arm_entry: dict[str, Any]) -> None:
    entry = {k: v for k, v in arm_entry.items() if k != "gripper"}
    with emulated_arm(entry) as (emulator, driver):
        assert emulator.emulator.card.n_axes == 5 and not driver.has_gripper
        q = _still(driver)
        requests = driver.counters.requests
        with pytest.raises(NoGripper, match=f"{emulator.device}: gripper target 1.0 given, but this arm has no"):
            driver.write(q, TS, gripper=1.0)
        assert driver.counters.requests == requests and driver.state is Lifecycle.ACTIVE
        driver.write(q, TS)  # without a gripper target everything works as before
        assert driver.read().gripper is None
        assert emulator.true_gripper_closure() is None


def test_controlled_stop_holds_a_closed_gripper(arm: tuple[EmulatedPulseCardArm, PulseCardDriver]) -> None:
    emulator, driver = arm
    _drive(driver, 1.0, FULL_STROKE_PERIODS)
    q = _still(driver)
    for k in range(1, 30):  # the joints are moving when the stop comes
        driver.write(q + 0.01 * k, TS)
        driver.read()
    driver.stop()
    state = driver.read()
    assert driver.state is Lifecycle.INACTIVE and np.all(state.velocities == 0.0)
    assert state.gripper == 1.0 and emulator.true_gripper_closure() == 1.0
    driver.enable()  # re-enabled, the gripper holds where it is until told otherwise
    _drive(driver, None, 3)
    assert driver.read().gripper == 1.0


def test_stop_during_a_close_never_opens_the_jaw(arm: tuple[EmulatedPulseCardArm, PulseCardDriver]) -> None:
    emulator, driver = arm
    closing = _drive(driver, 1.0, 3)
    assert 0.0 < closing[-1] < 1.0
    driver.stop()
    stopped = driver.read().gripper
    assert stopped is not None and closing[-1] <= stopped <= 1.0
    assert emulator.emulator.card.axes[GRIPPER_AXIS].rate == 0


def test_emergency_stop_leaves_the_jaw_and_recovery_holds_it(arm: tuple[EmulatedPulseCardArm,
                                                                        PulseCardDriver]) -> None:
    emulator, driver = arm
    _drive(driver, 1.0, FULL_STROKE_PERIODS)
    driver.emergency_stop()
    assert "estop" in driver.read().faults and driver.read().gripper == 1.0
    driver.recover()
    driver.enable()
    _drive(driver, None, 3)
    assert emulator.emulator.card.axes[GRIPPER_AXIS].position == driver.config.gripper.closed_steps  # type: ignore[union-attr]


def test_stalled_gripper_is_reported_by_name(arm_entry: dict[str, Any]) -> None:
    entry = copy.deepcopy(arm_entry)
    entry["gripper"]["stall_tolerance"] = 0.05
    with emulated_arm(entry) as (emulator, driver):
        emulator.inject("stall", "gripper")
        with pytest.raises(DeviceFault, match=r"stall \(gripper\)"):
            _drive(driver, 1.0, FULL_STROKE_PERIODS)
