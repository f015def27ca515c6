"""The emulated Dynamixel arm: one emulated servo per joint (and the gripper's) on a bus on a pty.

The mechanics come from the bench file's [driver] table, read here on their own (sim_backends
never imports drivers/): joint i is servo `id`; its real angle is the servo's shaft position
through the joint's gear ratio and direction, measured from the shaft position at which the joint
is at zero. A servo is mounted so that its shaft reads 2048 (its centre) minus `homing_offset` at
joint zero (the gripper's at shaft angle 0, from which `open` and `closed` count); the driver
writes that offset into the servo's Homing Offset, so the servo then reports 2048 there, and a
driver that gets the offset wrong sees the world in the wrong place. The gripper's closure is its
shaft angle along the open..closed travel. At start every joint is at zero (the home pose, as a
pulse card's counters start there) and the jaw is open.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Self

import numpy as np

from sim_backends.dynamixel.bus import DynamixelBusEmulator, ServoSpec
from sim_backends.dynamixel.faults import DynamixelFaultPlan
from sim_backends.emulated_arm import EmulatedArm, EmulatedArmError, EmulatorOptions, WireFaults
from sim_backends.link_faults import LinkFaults

COUNTS_PER_REV = 4096
CENTRE = 2048
_RAD_PER_COUNT = 2 * math.pi / COUNTS_PER_REV
HARDWARE_ERRORS = ("input_voltage", "overheating", "motor_encoder", "electrical_shock", "overload")


@dataclass(frozen=True)
class ServoJoint:
    """One servo-driven joint: its bus ID, servo turns per joint turn, direction, mounting offset [rad]."""

    name: str
    id: int
    gear_ratio: float = 1.0
    invert_dir: bool = False
    homing_offset: float = 0.0

    @property
    def zero_shaft(self) -> float:
        """The shaft position [counts] at which the joint is at zero."""
        return CENTRE - self.homing_offset / _RAD_PER_COUNT

    def angle(self, shaft: float) -> float:
        """The joint angle [rad] of a shaft position [counts]."""
        sign = -1.0 if self.invert_dir else 1.0
        return sign * (shaft - self.zero_shaft) * _RAD_PER_COUNT / self.gear_ratio


def _number(table: Mapping[str, Any], key: str, default: float, where: str) -> float:
    value = table.get(key, default)
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, int | float) for v in value) and value[1]:
        return float(value[0]) / float(value[1])
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EmulatedArmError(f"emulated dynamixel: {where}.{key}: expected a number, got {value!r}")
    return float(value)


def _servo_id(table: Mapping[str, Any], where: str) -> int:
    value = table.get("id")
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 252:
        raise EmulatedArmError(f"emulated dynamixel: {where}.id: expected a servo ID 0..252, got {value!r}")
    return value


class EmulatedDynamixelArm(EmulatedArm):
    """A `DynamixelBusEmulator` with the arm's servos, and the arm's ground truth from their shafts."""

    driver_name = "dynamixel"
    FAULTS = (*HARDWARE_ERRORS, "silent")
    DEVICE_WIDE_FAULTS = frozenset({"silent"})

    def __init__(self, joints: list[ServoJoint], gripper: tuple[ServoJoint, float, float] | None, model: dict[int, str],
                 baudrate: int, options: EmulatorOptions) -> None:
        super().__init__(options)
        self._joints = tuple(joints)
        self._gripper = gripper
        ids = [j.id for j in joints] + ([gripper[0].id] if gripper else [])
        if len(set(ids)) != len(ids):
            raise EmulatedArmError(f"emulated dynamixel: servo IDs must be unique, got {ids}")
        faults = options.faults
        if isinstance(faults, WireFaults):
            faults = DynamixelFaultPlan(**faults.link_fields())
        elif faults is not None and not isinstance(faults, DynamixelFaultPlan):
            raise EmulatedArmError(f"emulated dynamixel: faults must be WireFaults or a DynamixelFaultPlan, "
                                   f"got {type(faults).__name__}")
        specs = [ServoSpec(j.id, model.get(j.id, "XM430-W350"), shaft=j.zero_shaft) for j in joints]
        if gripper is not None:
            servo, open_, _closed = gripper  # the jaw starts open
            specs.append(ServoSpec(servo.id, model.get(servo.id, "XM430-W350"),
                                   shaft=servo.zero_shaft + open_ / _RAD_PER_COUNT))
        self.bus = DynamixelBusEmulator(specs, mode=options.mode, period_s=options.period_s, baudrate=baudrate,
                                        faults=faults, seed=options.seed)

    @classmethod
    def from_entry(cls, entry: Mapping[str, Any], options: EmulatorOptions) -> EmulatedDynamixelArm:
        """Factory of the emulated-arm registry: the arm a dynamixel [driver] table describes."""
        tables = entry.get("joints", [])
        if not isinstance(tables, list) or not all(isinstance(t, Mapping) for t in tables):
            raise EmulatedArmError("emulated dynamixel: [[driver.joints]] must be a list of tables")
        joints, models = [], {}
        for i, t in enumerate(tables):
            where = f"driver.joints[{i}]"
            joint = ServoJoint(str(t.get("name", f"joint{i}")), _servo_id(t, where),
                               _number(t, "gear_ratio", 1.0, where), bool(t.get("invert_dir", False)),
                               _number(t, "homing_offset", 0.0, where))
            if joint.gear_ratio <= 0:
                raise EmulatedArmError(f"emulated dynamixel: {where}.gear_ratio: must be positive")
            joints.append(joint)
            models[joint.id] = str(t.get("model", "XM430-W350"))
        gripper = None
        table = entry.get("gripper")
        if isinstance(table, Mapping):
            where = "driver.gripper"
            servo = ServoJoint("gripper", _servo_id(table, where), homing_offset=_number(table, "homing_offset", 0.0,
                                                                                          where))
            gripper = (servo, _number(table, "open", 0.0, where), _number(table, "closed", 1.0, where))
            if gripper[1] == gripper[2]:
                raise EmulatedArmError("emulated dynamixel: driver.gripper: open and closed must differ")
            models[servo.id] = str(table.get("model", "XM430-W350"))
        baudrate = entry.get("baudrate", 1_000_000)
        if isinstance(baudrate, bool) or not isinstance(baudrate, int):
            raise EmulatedArmError(f"emulated dynamixel: driver.baudrate: expected an integer, got {baudrate!r}")
        return cls(joints, gripper, models, baudrate, options)

    # --- the contract --------------------------------------------------------------------------
    @property
    def device(self) -> str:
        """What the driver opens: the bus's pty slave, by its in-line URL in lockstep (`start`)."""
        return self.bus.inline_url if self.bus.mode == "lockstep" else self.bus.device_path

    @property
    def lock(self) -> threading.RLock:
        """The bus's lock around its servos."""
        return self.bus.lock

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names from the bench file."""
        return tuple(j.name for j in self._joints)

    def start(self) -> Self:
        """Serve the bus on its pty: in lockstep in line (in the driver's thread, sim_backends/pty_server.py), in
        real time by its server thread."""
        if self.bus.mode == "lockstep":
            self.bus.start_inline()
        else:
            self.bus.start()
        return self

    def stop(self) -> None:
        """Stop serving; close the pty."""
        self.bus.stop()

    def unplug(self) -> None:
        """Hang up the pty."""
        self.bus.unplug()

    def true_joint_angles(self) -> np.ndarray:
        """Each joint's angle from its servo's real shaft position."""
        with self.bus.lock:
            shafts = [self.bus.servo(j.id).shaft for j in self._joints]
        return np.array([j.angle(s) for j, s in zip(self._joints, shafts, strict=True)])

    def true_gripper_closure(self) -> float | None:
        """The gripper shaft's position along the jaw travel (0 open .. 1 closed)."""
        if self._gripper is None:
            return None
        servo, open_, closed = self._gripper
        with self.bus.lock:
            angle = servo.angle(self.bus.servo(servo.id).shaft)
        return (angle - open_) / (closed - open_)

    def servo_id(self, joint: int) -> int:
        """The bus ID of joint index `joint` (the gripper after the joints)."""
        if joint == len(self._joints):
            if self._gripper is None:
                raise EmulatedArmError("emulated dynamixel: this arm has no gripper")
            return self._gripper[0].id
        return self._joints[joint].id

    def _inject(self, fault: str, joint: int | None) -> None:
        if fault == "silent":
            ids = [self.servo_id(joint)] if joint is not None else [*(j.id for j in self._joints),
                                                                    *([self._gripper[0].id] if self._gripper else [])]
            for i in ids:
                self.bus.set_silent(i, True)
            return
        if joint is None:
            raise EmulatedArmError(f"emulated dynamixel: fault {fault!r} needs a joint (a servo to fail)")
        self.bus.inject_hardware_error(self.servo_id(joint), fault)

    def link_faults(self) -> LinkFaults:
        """The link's fault plan."""
        return self.bus.faults

    def stats(self) -> dict[str, float]:
        """The bus emulator's counters."""
        return dataclasses.asdict(self.bus.stats)
