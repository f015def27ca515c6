"""The emulated pulse-card arm in one call: emulator up, driver opened through its pty, torn down."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

from drivers import make_driver
from drivers.pulse_card import PulseCardConfig, PulseCardDriver
from hil.config_files import BenchConfigError, builtin_config, driver_entry, load_toml
from sim_backends.pulse_card import FaultPlan, PulseCardEmulator

DEFAULT_BENCH = "pulse_card_5dof.toml"


def default_driver_entry() -> dict[str, Any]:
    """The [driver] table of the built-in 5-DOF bench file."""
    path = builtin_config(DEFAULT_BENCH)
    return driver_entry(load_toml(path), path)


@contextmanager
def emulated_pulse_card_arm(entry: Mapping[str, Any] | None = None, *, mode: str = "lockstep",
                            faults: FaultPlan | None = None,
                            enable: bool = True) -> Iterator[tuple[PulseCardEmulator, PulseCardDriver]]:
    """Start an emulated card with one axis per configured joint (plus one for a configured gripper)
    and yield it with an ACTIVE driver.

    Everything is closed on every exit path: driver first (it disables the card), then the emulator.
    """
    entry = dict(entry) if entry is not None else default_driver_entry()
    if entry.get("driver") != "pulse_card":
        raise BenchConfigError(f"the emulated arm needs driver = \"pulse_card\", got {entry.get('driver')!r}")
    n_axes = len(entry.get("joints", [])) + ("gripper" in entry)
    with PulseCardEmulator(n_axes=n_axes or 1, mode=mode, faults=faults) as emulator:
        driver = make_driver(entry, emulator.device_path)
        assert isinstance(driver, PulseCardDriver)
        with driver:
            driver.configure()
            if enable:
                driver.enable()
            yield emulator, driver


def true_joint_angles(emulator: PulseCardEmulator, config: PulseCardConfig) -> np.ndarray:
    """The arm's real joint angles [rad]: the emulated motors' positions (encoders), not the counters.

    This is the simulated world's ground truth (what the cameras see); the controller sees only
    the driver's measured state. `config` is the card's (the driver's `config`).
    """
    joints = config.joints
    with emulator.lock:
        steps = [emulator.card.axes[i].encoder for i in range(len(joints))]
    return np.array([j.to_angle(s) for j, s in zip(joints, steps, strict=True)])


def true_gripper_closure(emulator: PulseCardEmulator, config: PulseCardConfig) -> float | None:
    """The jaw's real closure (0 open .. 1 closed) from the emulated gripper motor's encoder; None without a gripper.

    The world's ground truth for grasping, next to `true_joint_angles`; the controller sees only
    the driver's measured `JointState.gripper`.
    """
    gripper = config.gripper
    if gripper is None:
        return None
    with emulator.lock:
        steps = emulator.card.axes[len(config.joints)].encoder
    return gripper.closure(steps)
