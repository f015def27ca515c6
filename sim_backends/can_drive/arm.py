"""The emulated CAN arm: one emulated CiA 402 drive per joint (and the gripper's) on a virtual CAN bus.

The mechanics come from the bench file's [driver] table (docs/can_arm_profile.md section 8), read
here on their own (sim_backends never imports drivers/): joint i is the drive with node ID
`node_id`; its real angle is sign x shaft increments x 2 pi / (counts_per_rev x gear_ratio), sign
-1 with `invert_dir`, from the drive's true (unquantised) shaft position. Every joint starts at 0
increments (homed, the home pose). The gripper is one more drive in profile position mode, whose
shaft starts at its `open` angle and whose closure is its shaft angle along the open..closed travel
(clipped to 0..1), or the jaw on bit 16 of a joint drive's digital outputs, which takes
`close_time` of drive time (SYNC periods) to travel and starts open.

Everything else a drive is told (limits, periods, heartbeat times, PDO layout) the driver writes by
SDO, as it would to a real drive; the table's other keys are the driver's business and not read.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Self

import numpy as np

from sim_backends.can_drive.bus import CanDriveBus
from sim_backends.can_drive.drive import DriveSpec, EmulatedDrive
from sim_backends.can_drive.faults import OVER_CURRENT, OVER_TEMPERATURE, OVER_VOLTAGE, CanFaultPlan
from sim_backends.can_drive.objects import HOST_NODE_ID
from sim_backends.emulated_arm import EmulatedArm, EmulatedArmError, EmulatorOptions, WireFaults
from sim_backends.link_faults import LinkFaults

_WHO = "emulated can_arm"
_MISSING = object()


@dataclass(frozen=True)
class DriveMechanics:
    """One drive's shaft: node ID, encoder increments per motor turn, motor turns per joint turn, direction."""

    name: str
    node_id: int
    counts_per_rev: int
    gear_ratio: Fraction
    invert_dir: bool = False

    @property
    def rad_per_increment(self) -> float:
        """The joint angle of one increment [rad] (unsigned)."""
        return 2 * math.pi / float(self.counts_per_rev * self.gear_ratio)

    def angle(self, increments: float) -> float:
        """The joint angle [rad] of a shaft position [increments]."""
        return (-1.0 if self.invert_dir else 1.0) * increments * self.rad_per_increment

    def increments(self, angle: float) -> float:
        """The shaft position [increments] of a joint angle [rad]."""
        return (-1.0 if self.invert_dir else 1.0) * angle / self.rad_per_increment


@dataclass(frozen=True)
class GripperDrive:
    """The gripper as one more 402 drive: its shaft, and the shaft angles [rad] of the open and closed jaw."""

    mechanics: DriveMechanics
    open: float
    closed: float


@dataclass(frozen=True)
class DigitalOutputGripper:
    """The gripper on bit 16 of the digital outputs of joint `joint`'s drive; `close_time` [s] of travel."""

    joint: str
    close_time: float


def _fail(where: str, key: str, expected: str, value: Any) -> EmulatedArmError:
    return EmulatedArmError(f"{_WHO}: {where}.{key}: expected {expected}, got {value!r}")


def _get(table: Mapping[str, Any], key: str, where: str, default: Any) -> Any:
    value = table.get(key, default)
    if value is _MISSING:
        raise EmulatedArmError(f"{_WHO}: {where}.{key}: expected a value (the key is required), got nothing")
    return value


def _int(table: Mapping[str, Any], key: str, where: str, lo: int, hi: int, default: Any = _MISSING) -> int:
    value = _get(table, key, where, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _fail(where, key, f"an integer {lo}..{hi}", value)
    return value


def _number(table: Mapping[str, Any], key: str, where: str, default: Any = _MISSING, *,
            positive: bool = False) -> float:
    value = _get(table, key, where, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or (positive and value <= 0):
        raise _fail(where, key, "a positive number" if positive else "a number", value)
    return float(value)


def _gear(table: Mapping[str, Any], where: str) -> Fraction:
    value = table.get("gear_ratio", 1)
    parts = value if isinstance(value, list) else [value, 1]
    if len(parts) != 2 or any(isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p)
                              or p <= 0 for p in parts):
        raise _fail(where, "gear_ratio", "a positive number or [num, den] of positive numbers", value)
    num, den = (Fraction(p).limit_denominator(10**9) for p in parts)
    return num / den


def _mechanics(table: Mapping[str, Any], where: str, name: str) -> DriveMechanics:
    invert = table.get("invert_dir", False)
    if not isinstance(invert, bool):
        raise _fail(where, "invert_dir", "true or false", invert)
    return DriveMechanics(name, _int(table, "node_id", where, 1, HOST_NODE_ID - 1),
                          _int(table, "counts_per_rev", where, 1, 1 << 31), _gear(table, where), invert)


def wire_plan(faults: Any) -> CanFaultPlan | None:
    """The CAN link's fault plan for `EmulatorOptions.faults` (WireFaults, a CanFaultPlan, or None)."""
    if faults is None or isinstance(faults, CanFaultPlan):
        return faults
    if isinstance(faults, WireFaults):
        return CanFaultPlan(**faults.link_fields())
    raise EmulatedArmError(f"{_WHO}: faults must be WireFaults or a CanFaultPlan, got {type(faults).__name__}")


class EmulatedCanArm(EmulatedArm):
    """A `CanDriveBus` with the arm's drives, and the arm's ground truth from their shafts."""

    driver_name = "can_arm"
    FAULTS = ("following_error", "over_current", "over_voltage", "over_temperature", "heartbeat_lost", "tpdo_drop",
              "bus_off", "silent")
    DEVICE_WIDE_FAULTS = frozenset({"bus_off", "silent"})
    SURVIVABLE_FAULTS = frozenset({"tpdo_drop"})  # one TPDO1 lost: a late period
    BACKGROUND_STATS = frozenset({"frames_received"})  # the master's heartbeat (COB 0x77F) on the wall clock

    def __init__(self, joints: list[DriveMechanics], gripper: GripperDrive | DigitalOutputGripper | None,
                 options: EmulatorOptions) -> None:
        super().__init__(options)
        self._joints = tuple(joints)
        self._gripper = gripper
        if not joints:
            raise EmulatedArmError(f"{_WHO}: [[driver.joints]] needs at least one joint")
        names = [j.name for j in joints]
        if len(set(names)) != len(names):
            raise EmulatedArmError(f"{_WHO}: joint names must be unique, got {names}")
        ids = [j.node_id for j in joints] + ([gripper.mechanics.node_id] if isinstance(gripper, GripperDrive) else [])
        if len(set(ids)) != len(ids):
            raise EmulatedArmError(f"{_WHO}: node IDs must be unique, got {ids}")
        jaw_on = gripper.joint if isinstance(gripper, DigitalOutputGripper) else None
        if jaw_on is not None and jaw_on not in names:
            raise EmulatedArmError(f"{_WHO}: driver.gripper.joint: expected one of {', '.join(names)}, got {jaw_on!r}")
        specs = [DriveSpec(j.node_id, j.name, jaw_close_time_s=gripper.close_time if j.name == jaw_on else None)
                 for j in joints]
        if isinstance(gripper, GripperDrive):
            m = gripper.mechanics
            specs.append(DriveSpec(m.node_id, "gripper", gripper_drive=True,
                                   initial_position=m.increments(gripper.open)))
        self.injected: dict[str, int] = dict.fromkeys(self.FAULTS, 0)
        try:
            self.bus = CanDriveBus(specs, mode=options.mode, period_s=options.period_s,
                                   faults=wire_plan(options.faults), seed=options.seed)
        except ValueError as exc:
            raise EmulatedArmError(f"{_WHO}: {exc}") from None

    @classmethod
    def from_entry(cls, entry: Mapping[str, Any], options: EmulatorOptions) -> EmulatedCanArm:
        """Factory of the emulated-arm registry: the arm a can_arm [driver] table describes."""
        tables = entry.get("joints")
        if not isinstance(tables, list) or not tables or not all(isinstance(t, Mapping) for t in tables):
            raise _fail("driver", "joints", "a list of [[driver.joints]] tables", tables)
        joints = []
        for i, table in enumerate(tables):
            where = f"driver.joints[{i}]"
            name = table.get("name", f"joint{i}")
            if not isinstance(name, str) or not name or name == "gripper":
                raise _fail(where, "name", "a joint name (not 'gripper')", name)
            joints.append(_mechanics(table, where, name))
        gripper: GripperDrive | DigitalOutputGripper | None = None
        table = entry.get("gripper")
        if table is not None:
            where = "driver.gripper"
            if not isinstance(table, Mapping):
                raise _fail("driver", "gripper", "a table", table)
            kind = table.get("kind", "drive")
            if kind == "drive":
                open_, closed = _number(table, "open", where), _number(table, "closed", where)
                if open_ == closed:
                    raise _fail(where, "closed", f"an angle other than open ({open_})", closed)
                gripper = GripperDrive(_mechanics(table, where, "gripper"), open_, closed)
            elif kind == "digital_output":
                joint = table.get("joint")
                if not isinstance(joint, str):
                    raise _fail(where, "joint", "the name of the joint whose drive has the output", joint)
                gripper = DigitalOutputGripper(joint, _number(table, "close_time", where, positive=True))
            else:
                raise _fail(where, "kind", "'drive' or 'digital_output'", kind)
        return cls(joints, gripper, options)

    # --- the contract --------------------------------------------------------------------------
    @property
    def device(self) -> str:
        """"virtual:<channel>": the python-can virtual bus the drives are on."""
        return self.bus.device

    @property
    def lock(self) -> threading.RLock:
        """The bus's lock around its drives."""
        return self.bus.lock

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names from the bench file."""
        return tuple(j.name for j in self._joints)

    @property
    def gripper(self) -> GripperDrive | DigitalOutputGripper | None:
        """The gripper's description (None: no gripper)."""
        return self._gripper

    def start(self) -> Self:
        """Open the bus and power the drives on."""
        self.bus.start()
        return self

    def stop(self) -> None:
        """Stop serving; shut the bus."""
        self.bus.stop()

    def unplug(self) -> None:
        """The bus goes away: nothing answers any more."""
        self.bus.unplug()

    def drive(self, joint: str | int) -> EmulatedDrive:
        """The drive of a joint (name or index; "gripper" or the index after the joints: the gripper's
        drive, which for a digital-output gripper is its joint's)."""
        names = (*self.joint_names, "gripper")
        index = names.index(joint) if isinstance(joint, str) and joint in names else joint
        if not isinstance(index, int) or not 0 <= index < len(names):
            raise EmulatedArmError(f"{_WHO}: no joint {joint!r} (joints: {', '.join(names)})")
        if index < len(self._joints):
            return self.bus.drive(self._joints[index].node_id)
        if isinstance(self._gripper, GripperDrive):
            return self.bus.drive(self._gripper.mechanics.node_id)
        if isinstance(self._gripper, DigitalOutputGripper):
            return self.drive(self._gripper.joint)
        raise EmulatedArmError(f"{_WHO}: this arm has no gripper")

    def block(self, joint: str | int, blocked: bool = True) -> None:
        """An obstruction on a joint: its shaft stops while the drive's demand goes on (until fault reset)."""
        with self.lock:
            self.drive(joint).axis.blocked = blocked

    def true_joint_angles(self) -> np.ndarray:
        """Each joint's angle from its drive's true (unquantised) shaft position."""
        with self.lock:
            shafts = [self.bus.drive(j.node_id).axis.position for j in self._joints]
        return np.array([j.angle(s) for j, s in zip(self._joints, shafts, strict=True)])

    def true_gripper_closure(self) -> float | None:
        """The jaw's closure: the gripper drive's shaft along open..closed (clipped), or the emulated jaw."""
        gripper = self._gripper
        if gripper is None:
            return None
        with self.lock:
            if isinstance(gripper, DigitalOutputGripper):
                return self.drive(gripper.joint).jaw_closure()
            angle = gripper.mechanics.angle(self.bus.drive(gripper.mechanics.node_id).axis.position)
        return min(1.0, max(0.0, (angle - gripper.open) / (gripper.closed - gripper.open)))

    def _drives(self, joint: int | None) -> list[EmulatedDrive]:
        if joint is None:
            return list(self.bus.drives)
        return [self.drive(joint)]

    def _inject(self, fault: str, joint: int | None) -> None:
        with self.lock:
            drives = self._drives(joint)
            self.injected[fault] += 1
            if fault == "bus_off":
                self.bus.bus_off([d.node_id for d in drives])
            elif fault == "silent":
                self.bus.set_silent([d.node_id for d in drives])
            for drive in drives:
                if fault == "following_error":
                    drive.axis.blocked = True
                elif fault == "over_current":
                    drive.inject(OVER_CURRENT)
                elif fault == "over_voltage":
                    drive.inject(OVER_VOLTAGE)
                elif fault == "over_temperature":
                    drive.inject(OVER_TEMPERATURE)
                elif fault == "heartbeat_lost":
                    drive.heartbeat_stopped = True
                elif fault == "tpdo_drop":
                    drive.drop_tpdo1 += 1

    def link_faults(self) -> LinkFaults:
        """The link's fault plan."""
        return self.bus.faults

    def stats(self) -> dict[str, float]:
        """The bus's and drives' counters, and the headline ones by the contract's names."""
        with self.lock:
            out: dict[str, float] = dict(self.bus.totals())
            out["pdos_sent"] = out["tpdo1_sent"] + out["tpdo2_sent"]
            out["bad_frames_ignored"] = out["unknown_frames"] + out["bad_broadcasts"] + out["bad_frames"]
            out["faults_injected"] = sum(self.injected.values())
            drives = self.bus.drives
            out["time_s"] = (max(d.sync_time_ns for d in drives) if self.mode == "lockstep"
                             else self.bus.now_ns()) / 1e9
        return out
