"""The emulated-arm contract: chosen by the bench file's driver name, reached only through the driver,
and the ground truth (true joint angles, jaw closure) the world reads, for every built-in arm."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from drivers import DriverError, Lifecycle
from hil.emulated.arm import default_driver_entry, emulated_arm
from hil.run.config_files import BenchConfigError
from sim_backends.emulated_arm import (
    EmulatedArmError,
    EmulatorOptions,
    WireFaults,
    available_emulators,
    make_emulated_arm,
)

TS = 0.02
BENCH_FILES = ["pulse_card_5dof.toml", "dynamixel_5dof.toml", "can_5dof.toml"]


def test_every_builtin_driver_has_an_emulated_arm() -> None:
    from drivers import available_drivers

    assert {"pulse_card", "dynamixel"} <= set(available_emulators())
    assert set(available_drivers()) <= set(available_emulators())


def test_unknown_driver_name_is_one_line_naming_the_available_arms() -> None:
    with pytest.raises(EmulatedArmError, match=r"no emulated arm for driver 'warp_drive'; available: .*pulse_card"):
        make_emulated_arm({"driver": "warp_drive"})
    with pytest.raises(BenchConfigError, match="no emulated arm for driver 'warp_drive'"), \
            emulated_arm({"driver": "warp_drive"}):
        pass


@pytest.mark.parametrize(("options", "message"), [
    ({"mode": "fast"}, r"mode must be one of lockstep, realtime, got 'fast'"),
    ({"period_s": 0.0}, r"period must be positive"),
])
def test_bad_options_are_refused(options: dict[str, Any], message: str) -> None:
    with pytest.raises(EmulatedArmError, match=message):
        EmulatorOptions(**options)


def test_wire_fault_probabilities_are_checked() -> None:
    with pytest.raises(EmulatedArmError, match=r"corrupt must be a probability in \[0, 1\], got 1.5"):
        WireFaults(corrupt=1.5)


@pytest.mark.parametrize("bench_file", BENCH_FILES)
def test_true_angles_follow_the_commands_through_the_real_transport(bench_file: str) -> None:
    """The world's truth and the driver's measurement agree to one device resolution after a move."""
    entry = default_driver_entry(bench_file)
    with emulated_arm(entry, period_s=TS) as (arm, driver):
        assert driver.device == arm.device and arm.joint_names == driver.joint_names  # a pty, a CAN channel
        q0 = arm.true_joint_angles()
        assert np.allclose(q0, 0.0, atol=1e-9)  # the arm starts in its home pose
        assert arm.true_gripper_closure() == pytest.approx(0.0, abs=1e-9)  # jaws open
        goal = np.array([0.10, -0.05, 0.08, -0.06, 0.12])
        for k in range(1, 151):  # a ramp of 2 mrad per period, then hold
            driver.write(np.clip(goal * k / 50, -np.abs(goal), np.abs(goal)), TS, gripper=1.0 if k == 1 else None)
            state = driver.read()
        resolution = np.array([j.resolution for j in driver.joints])
        assert np.all(np.abs(state.positions - goal) <= resolution)
        assert np.all(np.abs(arm.true_joint_angles() - state.positions) <= resolution)
        closure = arm.true_gripper_closure()
        assert state.gripper is not None and closure is not None
        assert closure >= 0.99 and abs(closure - state.gripper) < 0.01


@pytest.mark.parametrize("bench_file", BENCH_FILES)
def test_fault_requests_are_checked_by_name(bench_file: str) -> None:
    entry = default_driver_entry(bench_file)
    with emulated_arm(entry) as (arm, _driver):
        with pytest.raises(EmulatedArmError, match=r"cannot produce fault 'meteor'; it can: "):
            arm.inject("meteor")
        with pytest.raises(EmulatedArmError, match=r"has no joint 'tail' \(joints: base, shoulder"):
            arm.inject(arm.FAULTS[0], "tail")
        assert set(arm.FAULTS) >= arm.DEVICE_WIDE_FAULTS and "silent" in arm.DEVICE_WIDE_FAULTS


@pytest.mark.parametrize("bench_file", BENCH_FILES)
def test_a_silent_device_becomes_a_named_driver_error(bench_file: str) -> None:
    entry = default_driver_entry(bench_file)
    with emulated_arm(entry) as (arm, driver):
        q = driver.read().positions
        arm.inject("silent")
        with pytest.raises(DriverError) as err:
            for _ in range(driver.link.budget + 1):  # late periods first, then the named error
                driver.write(q, TS)
                driver.read()
        assert arm.device in str(err.value) and driver.state is Lifecycle.ERROR


def test_pulse_card_arm_takes_its_own_fault_plan_too() -> None:
    from sim_backends.pulse_card import FaultPlan

    plan = FaultPlan(seed=1, drop_tx=0.0)
    arm = make_emulated_arm(default_driver_entry(), EmulatorOptions(faults=plan))
    assert arm.emulator.faults is plan  # type: ignore[attr-defined]
    with pytest.raises(EmulatedArmError, match="faults must be WireFaults or a pulse-card FaultPlan"):
        make_emulated_arm(default_driver_entry(), EmulatorOptions(faults="lots"))


def test_dynamixel_mounting_offset_and_direction_reach_the_world() -> None:
    """A servo mounted off centre (homing_offset) and one mounted reversed (invert_dir): the driver's
    Homing Offset and sign put the measured joints where the emulated mechanics put the real ones."""
    entry = default_driver_entry("dynamixel_5dof.toml")
    entry["joints"][0]["homing_offset"] = 0.3
    entry["joints"][1]["invert_dir"] = True
    with emulated_arm(entry, period_s=TS) as (arm, driver):
        resolution = driver.joints[0].resolution
        assert np.all(np.abs(driver.read().positions) <= resolution)  # both read zero at the home pose
        goal = np.array([0.2, 0.15, 0.0, 0.0, 0.0])
        for k in range(1, 81):
            driver.write(goal * min(1.0, k / 40), TS)
            state = driver.read()
        assert np.all(np.abs(state.positions - goal) <= resolution)
        assert np.all(np.abs(arm.true_joint_angles() - goal) <= resolution)
        with arm.lock:  # the reversed servo really turned the other way
            assert arm.bus.servo(2).shaft < 2048  # type: ignore[attr-defined]


@pytest.mark.parametrize("bench_file", BENCH_FILES)
def test_wire_faults_reach_the_link_and_the_driver_rides_them_out(bench_file: str) -> None:
    """The same seeded WireFaults on every arm: counted in the emulator's stats, absorbed by the driver."""
    entry = default_driver_entry(bench_file)
    with emulated_arm(entry, period_s=TS, faults=WireFaults(corrupt=0.01, seed=4)) as (arm, driver):
        goal = np.full(5, 0.05)
        for k in range(1, 101):
            driver.write(goal * min(1.0, k / 40), TS)
            state = driver.read()
        stats = arm.stats()
        assert stats["corrupted_rx"] + stats["corrupted_tx"] > 0
        assert np.all(np.abs(state.positions - goal) <= np.array([j.resolution for j in driver.joints]))
