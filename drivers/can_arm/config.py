"""Configuration of a CAN arm: the bench file's [driver] table (docs/can_arm_profile.md section 8).

`CanArmConfig.from_mapping` validates it (the pydantic schema below, on drivers/config_schema.py;
one-line `ConfigError`s that name the key) and turns it into what the driver writes: per joint the
node ID, its `Scale` (drivers/can_arm/units.py) and the values of 0x607D, 0x607F, 0x60C5/0x6085
and 0x6065 in increments; the gripper as one more drive in profile position mode or as a digital
output of a joint's drive; and the timing keys.

Cross-field rules: node IDs unique among the joints and the gripper drive, and none 127 (the
host's heartbeat); joint names unique, and none "gripper" when there is a gripper; a
digital-output gripper's `joint` names a joint; every converted value fits its object; the
heartbeat timeouts longer than the heartbeat period they watch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from typing import Any, Literal, Self

from pydantic import Field, ValidationError, field_validator, model_validator

from drivers.can_arm.profile import CAN_BITRATES, HOST_NODE_ID
from drivers.can_arm.units import Scale
from drivers.config_schema import GearRatio, Schema, bad_value, error_line
from drivers.errors import ConfigError
from drivers.jaw import jaw_closure, jaw_position
from drivers.link_health import DEFAULT_LATE_BUDGET

GRIPPER_NAME = "gripper"
"""The gripper drive's name in fault messages (no joint may take it when there is a gripper)."""
I32_MAX = 2**31 - 1
U32_MAX = 2**32 - 1


@dataclass(frozen=True)
class DriveJoint:
    """One joint: its drive's node ID, limits [rad], scale, speed limits [rad/s, rad/s^2], following error [rad]."""

    name: str
    node_id: int
    lower: float
    upper: float
    scale: Scale
    max_velocity: float
    max_acceleration: float
    following_error: float

    @property
    def resolution(self) -> float:
        """One increment [rad]."""
        return self.scale.rad_per_increment

    @cached_property
    def position_limits(self) -> tuple[int, int]:
        """0x607D:1,2 [increments]: the whole increments inside [lower, upper]."""
        return self.scale.limits(self.lower, self.upper)

    @cached_property
    def velocity_increments(self) -> int:
        """0x607F [increments/s]: max_velocity, rounded down (the drive never exceeds max_velocity)."""
        return math.floor(self.scale.rate(self.max_velocity) + 1e-9)

    @cached_property
    def acceleration_increments(self) -> int:
        """0x60C5 and 0x6085 [increments/s^2]: max_acceleration, rounded down."""
        return math.floor(self.scale.rate(self.max_acceleration) + 1e-9)

    @cached_property
    def following_window(self) -> int:
        """0x6065 [increments]: following_error, rounded."""
        return round(self.scale.rate(self.following_error))


@dataclass(frozen=True)
class DriveGripper:
    """A parallel-jaw gripper on its own 402 drive in profile position mode: the drive's node ID and scale, the
    shaft angles [rad] of the open and the closed jaw, its speed limits. Closure (0.0 open .. 1.0 closed) maps
    linearly onto the increments between the two ends."""

    node_id: int
    scale: Scale
    open: float
    closed: float
    max_velocity: float
    max_acceleration: float

    kind: Literal["drive"] = "drive"

    @cached_property
    def open_increments(self) -> int:
        """Position of the fully open jaw [increments]."""
        return self.scale.increments(self.open)

    @cached_property
    def closed_increments(self) -> int:
        """Position of the fully closed jaw [increments]."""
        return self.scale.increments(self.closed)

    @property
    def position_limits(self) -> tuple[int, int]:
        """0x607D:1,2: the jaw's travel [increments]."""
        ends = (self.open_increments, self.closed_increments)
        return min(ends), max(ends)

    @cached_property
    def velocity_increments(self) -> int:
        """0x6081 and 0x607F [increments/s]."""
        return math.floor(self.scale.rate(self.max_velocity) + 1e-9)

    @cached_property
    def acceleration_increments(self) -> int:
        """0x60C5 and 0x6085 [increments/s^2]."""
        return math.floor(self.scale.rate(self.max_acceleration) + 1e-9)

    def target_increments(self, closure: float) -> int:
        """The target position of a closure in [0, 1] (round half to even)."""
        return jaw_position(self.open_increments, self.closed_increments, closure)

    def closure(self, increments: int) -> float:
        """The closure of a position: 0.0 at the open end, 1.0 at the closed end (clipped to [0, 1])."""
        return jaw_closure(self.open_increments, self.closed_increments, increments)


@dataclass(frozen=True)
class OutputGripper:
    """A gripper switched by bit 16 of 0x60FE:1 on the drive of joint `joint` (set: closed), its jaw reported by
    bits 16 (closed) and 17 (open) of that drive's 0x60FD; `close_time` [s] is the jaw's stroke time."""

    joint: str
    close_time: float

    kind: Literal["digital_output"] = "digital_output"


@dataclass(frozen=True)
class CanArmConfig:
    """Everything the CAN arm driver needs besides the device string."""

    joints: tuple[DriveJoint, ...]
    gripper: DriveGripper | OutputGripper | None = None
    bitrate: int = 1_000_000
    heartbeat_ms: int = 100
    heartbeat_timeout_ms: int = 350
    host_timeout_ms: int = 500
    pdo_timeout: float = 0.05
    late_budget: int = DEFAULT_LATE_BUDGET
    boot_timeout: float = 2.0
    state_timeout: float = 0.5

    @property
    def node_ids(self) -> tuple[int, ...]:
        """Every drive on the bus, in command order: the joints, then the gripper drive."""
        extra = (self.gripper.node_id,) if isinstance(self.gripper, DriveGripper) else ()
        return tuple(j.node_id for j in self.joints) + extra

    @property
    def names(self) -> tuple[str, ...]:
        """The name of each drive in `node_ids` order: joint names, then "gripper"."""
        extra = (GRIPPER_NAME,) if isinstance(self.gripper, DriveGripper) else ()
        return tuple(j.name for j in self.joints) + extra

    @classmethod
    def from_mapping(cls, entry: Mapping[str, Any], source: str = "can_arm driver config") -> CanArmConfig:
        """Validate a config entry; raises ConfigError naming `source`, the key and the problem (one line)."""
        try:
            table = _Entry.model_validate(entry)
        except ValidationError as exc:
            gripper = entry.get("gripper") if isinstance(entry, Mapping) else None
            output = isinstance(gripper, Mapping) and gripper.get("kind") == "digital_output"
            raise ConfigError(source, error_line(exc, model=_EntryOutputGripper if output else _Entry)) from None
        return cls(joints=tuple(j.to_joint() for j in table.joints),
                   gripper=None if table.gripper is None else table.gripper.to_gripper(),
                   bitrate=table.bitrate, heartbeat_ms=table.heartbeat_ms,
                   heartbeat_timeout_ms=table.heartbeat_timeout_ms, host_timeout_ms=table.host_timeout_ms,
                   pdo_timeout=table.pdo_timeout, late_budget=table.late_budget, boot_timeout=table.boot_timeout,
                   state_timeout=table.state_timeout)


# --- the [driver] table's schema ----------------------------------------------------------------

def _fits(key: str, value: float, increments: int, high: int, unit: str, obj: str) -> None:
    """Refuse a SI value whose increments fall outside 1..high of its object."""
    if not 1 <= increments <= high:
        raise bad_value(f"a value that is 1..{high} {unit} in {obj} (this is {increments})", value, key)


class _Drive(Schema):
    """What every drive table has: its node ID and encoder scale."""

    node_id: int = Field(ge=1, le=127)
    counts_per_rev: int = Field(ge=1, le=I32_MAX)
    gear_ratio: GearRatio = Fraction(1)

    @field_validator("node_id")
    @classmethod
    def _not_the_host(cls, value: int) -> int:
        if value == HOST_NODE_ID:
            raise ValueError(f"a node ID 1..126 ({HOST_NODE_ID} is the host's own heartbeat)")
        return value

    def scale(self, invert_dir: bool = False) -> Scale:
        return Scale(self.counts_per_rev, self.gear_ratio, invert_dir)


class _Joint(_Drive):
    """One [[driver.joints]] table."""

    name: str = Field(min_length=1)
    lower: float
    upper: float
    invert_dir: bool = False
    max_velocity: float = Field(gt=0.0)
    max_acceleration: float = Field(gt=0.0)
    following_error: float = Field(gt=0.0)

    @model_validator(mode="after")
    def _in_increments(self) -> Self:
        if not self.lower < self.upper:
            raise bad_value(f"a value below upper ({self.upper})", self.lower, "lower")
        joint = self.to_joint()
        low, high = joint.position_limits
        for key, increments in (("lower", low), ("upper", high)):
            if not -I32_MAX - 1 <= increments <= I32_MAX:
                raise bad_value(f"a limit within the drive's 32-bit position (this is {increments} increments)",
                                getattr(self, key), key)
        if low > high:
            raise bad_value(f"a value at least one increment ({joint.resolution:.6g} rad) below upper",
                            self.lower, "lower")
        _fits("max_velocity", self.max_velocity, joint.velocity_increments, U32_MAX, "increments/s", "0x607F")
        _fits("max_acceleration", self.max_acceleration, joint.acceleration_increments, U32_MAX,
              "increments/s^2", "0x60C5")
        _fits("following_error", self.following_error, joint.following_window, U32_MAX, "increments", "0x6065")
        return self

    def to_joint(self) -> DriveJoint:
        return DriveJoint(name=self.name, node_id=self.node_id, lower=self.lower, upper=self.upper,
                          scale=self.scale(self.invert_dir), max_velocity=self.max_velocity,
                          max_acceleration=self.max_acceleration, following_error=self.following_error)


class _DriveGripper(_Drive):
    """The [driver.gripper] table of kind "drive"."""

    kind: Literal["drive"]
    open: float
    closed: float
    max_velocity: float = Field(gt=0.0)
    max_acceleration: float = Field(gt=0.0)

    @model_validator(mode="after")
    def _in_increments(self) -> Self:
        gripper = self.to_gripper()
        for key in ("open", "closed"):
            increments = self.scale().increments(getattr(self, key))
            if not -I32_MAX - 1 <= increments <= I32_MAX:
                raise bad_value(f"an angle within the drive's 32-bit position (this is {increments} increments)",
                                getattr(self, key), key)
        if gripper.open_increments == gripper.closed_increments:
            raise bad_value(f"a value at least one increment ({self.scale().rad_per_increment:.6g} rad) from open "
                            f"({self.open})", self.closed, "closed")
        _fits("max_velocity", self.max_velocity, gripper.velocity_increments, U32_MAX, "increments/s", "0x6081")
        _fits("max_acceleration", self.max_acceleration, gripper.acceleration_increments, U32_MAX,
              "increments/s^2", "0x60C5")
        return self

    def to_gripper(self) -> DriveGripper:
        return DriveGripper(node_id=self.node_id, scale=self.scale(), open=self.open, closed=self.closed,
                            max_velocity=self.max_velocity, max_acceleration=self.max_acceleration)


class _OutputGripper(Schema):
    """The [driver.gripper] table of kind "digital_output"."""

    kind: Literal["digital_output"]
    joint: str = Field(min_length=1)
    close_time: float = Field(0.4, gt=0.0)

    def to_gripper(self) -> OutputGripper:
        return OutputGripper(joint=self.joint, close_time=self.close_time)


_GRIPPER_KINDS: dict[str, type[Schema]] = {"drive": _DriveGripper, "digital_output": _OutputGripper}


class _Entry(Schema):
    """The [driver] table of a CAN arm bench."""

    driver: str = "can_arm"
    bitrate: int = 1_000_000
    heartbeat_ms: int = Field(100, ge=0, le=65535)
    heartbeat_timeout_ms: int = Field(350, ge=1, le=65535)
    host_timeout_ms: int = Field(500, ge=0, le=65535)
    pdo_timeout: float = Field(0.05, gt=0.0, le=1.0)
    late_budget: int = Field(DEFAULT_LATE_BUDGET, ge=0, le=10_000)
    boot_timeout: float = Field(2.0, gt=0.0, le=60.0)
    state_timeout: float = Field(0.5, gt=0.0, le=10.0)
    joints: list[_Joint] = Field(min_length=1)
    gripper: _DriveGripper | _OutputGripper | None = None

    @field_validator("bitrate")
    @classmethod
    def _can_rate(cls, value: int) -> int:
        if value not in CAN_BITRATES:
            raise ValueError(f"a CiA 301 bit rate ({', '.join(str(b) for b in CAN_BITRATES)})")
        return value

    @field_validator("gripper", mode="before")
    @classmethod
    def _by_kind(cls, value: Any) -> Any:
        """The gripper table validated by the model its `kind` names (so errors name its keys, not the union's)."""
        if value is None:
            return None
        if not isinstance(value, Mapping):
            raise bad_value("a table", value)
        kind = value.get("kind")
        if not isinstance(kind, str) or kind not in _GRIPPER_KINDS:
            raise bad_value(" or ".join(f'"{k}"' for k in _GRIPPER_KINDS), kind, "kind")
        return _GRIPPER_KINDS[kind].model_validate(value)

    @model_validator(mode="after")
    def _one_bus(self) -> Self:
        names = [j.name for j in self.joints]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise bad_value("a name no other joint has", name, "joints", i, "name")
            if name == GRIPPER_NAME and self.gripper is not None:
                raise bad_value(f"a name other than {GRIPPER_NAME!r} (there is a gripper)", name, "joints", i, "name")
        drives: list[tuple[tuple[str | int, ...], int]] = [(("joints", i), j.node_id)
                                                           for i, j in enumerate(self.joints)]
        if isinstance(self.gripper, _DriveGripper):
            drives.append((("gripper",), self.gripper.node_id))
        seen: set[int] = set()
        for where, node_id in drives:
            if node_id in seen:
                raise bad_value("a node ID no other drive on the bus has", node_id, *where, "node_id")
            seen.add(node_id)
        if isinstance(self.gripper, _OutputGripper) and self.gripper.joint not in names:
            raise bad_value(f"the name of a joint ({', '.join(names)})", self.gripper.joint, "gripper", "joint")
        if self.heartbeat_ms and self.heartbeat_timeout_ms <= self.heartbeat_ms:
            raise bad_value(f"a timeout longer than heartbeat_ms ({self.heartbeat_ms})", self.heartbeat_timeout_ms,
                            "heartbeat_timeout_ms")
        if self.host_timeout_ms and not self.heartbeat_ms:
            raise bad_value("0 (off): with heartbeat_ms = 0 the host sends no heartbeat", self.host_timeout_ms,
                            "host_timeout_ms")
        if self.host_timeout_ms and self.host_timeout_ms <= self.heartbeat_ms:
            raise bad_value(f"0 (off) or a timeout longer than heartbeat_ms ({self.heartbeat_ms})",
                            self.host_timeout_ms, "host_timeout_ms")
        return self


class _EntryOutputGripper(_Entry):
    """`_Entry` as `error_line` should see it when the gripper is a digital output (to list that kind's keys)."""

    gripper: _OutputGripper | None = None  # type: ignore[assignment]


__all__ = ["GRIPPER_NAME", "CanArmConfig", "DriveGripper", "DriveJoint", "OutputGripper"]
