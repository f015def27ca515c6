"""The emulated pulse-card arm: the card on its pty, and the arm's joint angles from its motors.

The mechanics come from the bench file's [driver] table, read here on their own (sim_backends
never imports drivers/): each joint's drive train fixes its step angle, and the motor's position
since the last ZERO (the card's encoder) times that angle, from the joint's `home`, is the joint's
real angle. The gripper's closure is its motor's position along the jaw travel, whose ends are the
whole steps inside the `open` and `closed` angles (where the card's soft limits stop the motor).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Self

import numpy as np

from sim_backends.emulated_arm import EmulatedArm, EmulatedArmError, EmulatorOptions, WireFaults
from sim_backends.link_faults import LinkFaults
from sim_backends.pulse_card.emulator import PulseCardEmulator
from sim_backends.pulse_card.faults import FaultPlan


@dataclass(frozen=True)
class StepperMechanics:
    """One axis' drive train: the joint angle of one motor step [rad] and the angle at counter 0."""

    step_angle: float
    home: float = 0.0

    @classmethod
    def of(cls, table: Mapping[str, Any], where: str) -> StepperMechanics:
        """From a joint or gripper table (`steps_per_rev`, `microsteps`, `gear_ratio`, `home`)."""
        try:
            gear_value = table.get("gear_ratio", 1)
            gear = (Fraction(int(gear_value[0]), int(gear_value[1])) if isinstance(gear_value, list)
                    else Fraction(gear_value).limit_denominator(1000))
            steps = Fraction(int(table.get("steps_per_rev", 200)) * int(table.get("microsteps", 8))) * gear
            home = float(table.get("home", 0.0))
        except (TypeError, ValueError, ZeroDivisionError, IndexError) as exc:
            raise EmulatedArmError(f"emulated pulse card: {where}: bad drive train ({exc})") from None
        if steps <= 0:
            raise EmulatedArmError(f"emulated pulse card: {where}: steps per joint turn must be positive")
        return cls(float(2 * math.pi / steps), home)

    def angle(self, steps: int) -> float:
        """The joint angle [rad] of a motor position in steps from counter 0."""
        return self.home + steps * self.step_angle


class EmulatedPulseCardArm(EmulatedArm):
    """A `PulseCardEmulator` with one axis per joint (plus the gripper's), and the arm's truth."""

    driver_name = "pulse_card"
    FAULTS = ("stall", "limit_switch", "driver_fault", "silent")
    DEVICE_WIDE_FAULTS = frozenset({"driver_fault", "silent"})  # DRIVER is card-wide (protocol: fault_axes)

    def __init__(self, joints: list[tuple[str, StepperMechanics]], gripper: tuple[StepperMechanics, int, int] | None,
                 options: EmulatorOptions) -> None:
        super().__init__(options)
        self._names = tuple(name for name, _ in joints)
        self._mechanics = tuple(m for _, m in joints)
        self._gripper = gripper
        faults = options.faults
        if isinstance(faults, WireFaults):
            faults = FaultPlan(**faults.link_fields())
        elif faults is not None and not isinstance(faults, FaultPlan):
            raise EmulatedArmError(f"emulated pulse card: faults must be WireFaults or a pulse-card FaultPlan, "
                                   f"got {type(faults).__name__}")
        n_axes = len(joints) + (gripper is not None)
        self.emulator = PulseCardEmulator(n_axes=n_axes or 1, mode=options.mode, faults=faults, seed=options.seed)

    @classmethod
    def from_entry(cls, entry: Mapping[str, Any], options: EmulatorOptions) -> EmulatedPulseCardArm:
        """Factory of the emulated-arm registry: the arm a pulse-card [driver] table describes."""
        tables = entry.get("joints", [])
        if not isinstance(tables, list) or not all(isinstance(t, Mapping) for t in tables):
            raise EmulatedArmError("emulated pulse card: [[driver.joints]] must be a list of tables")
        joints = [(str(t.get("name", f"joint{i}")), StepperMechanics.of(t, f"driver.joints[{i}]"))
                  for i, t in enumerate(tables)]
        gripper = None
        table = entry.get("gripper")
        if isinstance(table, Mapping):
            mech = StepperMechanics.of({**table, "home": 0.0}, "driver.gripper")
            try:
                ends = sorted((float(table["open"]), float(table["closed"])))
            except (KeyError, TypeError, ValueError):
                raise EmulatedArmError("emulated pulse card: driver.gripper needs numbers open and closed") from None
            # the whole steps inside the travel: the card's soft limits, where the motor stops
            lo = math.ceil(ends[0] / mech.step_angle - 1e-9)
            hi = math.floor(ends[1] / mech.step_angle + 1e-9)
            opening_up = float(table["open"]) < float(table["closed"])
            gripper = (mech, lo if opening_up else hi, hi if opening_up else lo)
        return cls(joints, gripper, options)

    # --- the contract --------------------------------------------------------------------------
    @property
    def device(self) -> str:
        """What the driver opens: the card's pty slave, by its in-line URL in lockstep (`start`)."""
        return self.emulator.inline_url if self.emulator.mode == "lockstep" else self.emulator.device_path

    @property
    def lock(self) -> threading.RLock:
        """The emulator's lock around the card."""
        return self.emulator.lock

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names from the bench file, in card axis order."""
        return self._names

    def start(self) -> Self:
        """Serve the card on its pty: in lockstep in line (in the driver's thread, sim_backends/pty_server.py),
        in real time by its server thread."""
        if self.emulator.mode == "lockstep":
            self.emulator.start_inline()
        else:
            self.emulator.start()
        return self

    def stop(self) -> None:
        """Stop serving; close the pty."""
        self.emulator.stop()

    def unplug(self) -> None:
        """Hang up the pty."""
        self.emulator.unplug()

    def true_joint_angles(self) -> np.ndarray:
        """Each joint's angle from its motor's real position since the last ZERO (the encoder)."""
        with self.emulator.lock:
            steps = [self.emulator.card.axes[i].encoder for i in range(len(self._mechanics))]
        return np.array([m.angle(s) for m, s in zip(self._mechanics, steps, strict=True)])

    def true_gripper_closure(self) -> float | None:
        """The gripper motor's position along the jaw travel (0 at the open end, 1 at the closed end)."""
        if self._gripper is None:
            return None
        _mech, open_steps, closed_steps = self._gripper
        with self.emulator.lock:
            steps = self.emulator.card.axes[len(self._mechanics)].encoder
        return (steps - open_steps) / (closed_steps - open_steps)

    def _inject(self, fault: str, joint: int | None) -> None:
        if fault == "stall":
            self.emulator.stall_axis(0 if joint is None else joint)
        elif fault == "limit_switch":
            self.emulator.trip_limit_switch(0 if joint is None else joint)
        elif fault == "driver_fault":
            self.emulator.driver_fault()
        else:
            self.emulator.set_silent(True)

    def link_faults(self) -> LinkFaults:
        """The link's fault plan."""
        return self.emulator.faults

    def stats(self) -> dict[str, float]:
        """The card emulator's frame counters."""
        return dataclasses.asdict(self.emulator.stats)
