"""Configuration of a Dynamixel arm: SI in, control-table counts out.

A configuration entry (the [driver] table of a bench file, or a dict) names the bus settings,
every joint (one servo each: its bus ID, model, limits and drive train) and optionally a
servo-driven parallel-jaw gripper. `DynamixelConfig.from_mapping` validates it with one-line
`ConfigError`s that name the key, and each joint and the gripper know their counts: the position
limits, Homing Offset, Velocity Limit, Profile Velocity/Acceleration and Current Limit the
driver writes. The mapping between a joint angle q [rad] and the servo's Present Position is

    q = sign * (counts - 2048) * 2 pi / 4096 / gear_ratio        (sign = -1 with invert_dir)

after the servo's Homing Offset (written from `homing_offset`, rad of the servo shaft) has made
the servo itself read 2048 at joint zero.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from typing import Any, Self

from pydantic import Field, ValidationError, field_validator, model_validator

from drivers.config_schema import GearRatio, Schema, bad_value, error_line
from drivers.dynamixel.control_table import (
    BAUD_RATES,
    CENTRE_COUNTS,
    COUNTS_PER_REV,
    HOMING_OFFSET_POSITION_MODE,
    MODELS,
    OPERATING_MODE_CURRENT_POSITION,
    OPERATING_MODE_POSITION,
    RAD_PER_COUNT,
    RETURN_DELAY_UNIT,
    WATCHDOG_UNIT,
    Model,
    acceleration_counts,
    current_counts,
    position_counts,
    return_delay_counts,
    velocity_counts,
    watchdog_counts,
)
from drivers.errors import ConfigError
from drivers.jaw import jaw_closure, jaw_position

GRIPPER_NAME = "gripper"
"""The gripper's name in fault messages (no joint may take it when there is a gripper)."""

@dataclass(frozen=True)
class Servo:
    """What every servo on the bus has: ID, model, Homing Offset, speed and current limits (counts)."""

    id: int
    model: Model
    homing_offset_counts: int
    velocity_limit: int
    profile_velocity: int
    profile_acceleration: int
    current_limit: int
    min_position: int
    max_position: int
    operating_mode: int


@dataclass(frozen=True)
class ServoJoint:
    """One servo-driven joint, SI units; `servo` holds the counts the driver writes."""

    name: str
    lower: float
    upper: float
    gear: Fraction
    invert_dir: bool
    homing_offset: float
    max_velocity: float
    max_acceleration: float
    current_limit: float
    servo: Servo

    @property
    def id(self) -> int:
        """The servo's bus ID."""
        return self.servo.id

    @cached_property
    def sign(self) -> int:
        """+1, or -1 with invert_dir."""
        return -1 if self.invert_dir else 1

    @cached_property
    def rad_per_count(self) -> float:
        """Joint angle of one position count [rad]."""
        return RAD_PER_COUNT / float(self.gear)

    def to_counts(self, angle: float) -> int:
        """Goal Position of a joint angle [rad] (round half to even), inside the servo's position limits."""
        counts = CENTRE_COUNTS + round(self.sign * angle / self.rad_per_count)
        return min(max(counts, self.servo.min_position), self.servo.max_position)

    def to_angle(self, counts: int) -> float:
        """Joint angle [rad] of a Present Position."""
        return self.sign * (counts - CENTRE_COUNTS) * self.rad_per_count


@dataclass(frozen=True)
class ServoGripper:
    """A servo-driven parallel-jaw gripper: the shaft angles [rad from the servo's centre] of the open and
    closed jaw, and the squeeze current [A] (Goal Current in current-based position mode).

    Closure, 0.0 open .. 1.0 closed, maps linearly onto the whole counts between the two ends.
    """

    open: float
    closed: float
    max_velocity: float
    max_acceleration: float
    grasp_current: float
    current_limit: float
    homing_offset: float
    servo: Servo

    @property
    def id(self) -> int:
        """The servo's bus ID."""
        return self.servo.id

    @cached_property
    def open_counts(self) -> int:
        """Position of the fully open jaw."""
        return CENTRE_COUNTS + round(self.open / RAD_PER_COUNT)

    @cached_property
    def closed_counts(self) -> int:
        """Position of the fully closed jaw."""
        return CENTRE_COUNTS + round(self.closed / RAD_PER_COUNT)

    @cached_property
    def grasp_current_counts(self) -> int:
        """Goal Current while grasping [2.69 mA counts]."""
        return current_counts(self.grasp_current)

    def target_counts(self, closure: float) -> int:
        """Goal Position of a closure in [0, 1] (round half to even)."""
        return jaw_position(self.open_counts, self.closed_counts, closure)

    def closure(self, counts: int) -> float:
        """Closure of a Present Position: 0.0 at the open end, 1.0 at the closed end (clipped to [0, 1])."""
        return jaw_closure(self.open_counts, self.closed_counts, counts)


@dataclass(frozen=True)
class DynamixelConfig:
    """Everything the Dynamixel driver needs besides the device string."""

    joints: tuple[ServoJoint, ...]
    gripper: ServoGripper | None = None
    baudrate: int = 1_000_000
    retries: int = 2
    late_budget: int = 5
    watchdog: float = 0.5
    return_delay: float = 0.0
    fast_sync_read: bool = True
    latency_timer: float = 0.016

    @property
    def servos(self) -> tuple[Servo, ...]:
        """Every servo on the bus, in command order: the joints, then the gripper's."""
        return tuple(j.servo for j in self.joints) + ((self.gripper.servo,) if self.gripper else ())

    @property
    def ids(self) -> tuple[int, ...]:
        """Every servo ID, in command order."""
        return tuple(s.id for s in self.servos)

    @property
    def names(self) -> tuple[str, ...]:
        """The name of each servo in `ids` order: joint names, then "gripper"."""
        return tuple(j.name for j in self.joints) + ((GRIPPER_NAME,) if self.gripper else ())

    @property
    def watchdog_counts(self) -> int:
        """Bus Watchdog value (20 ms counts; 0 off)."""
        return watchdog_counts(self.watchdog)

    @property
    def return_delay_counts(self) -> int:
        """Return Delay Time value (2 us counts)."""
        return return_delay_counts(self.return_delay)

    @classmethod
    def from_mapping(cls, entry: Mapping[str, Any], source: str = "dynamixel driver config") -> DynamixelConfig:
        """Validate a config entry; raises ConfigError naming `source`, the key and the problem (one line)."""
        try:
            table = _Entry.model_validate(entry)
        except ValidationError as exc:
            raise ConfigError(source, error_line(exc, model=_Entry)) from None
        return cls(joints=tuple(j.to_joint() for j in table.joints),
                   gripper=None if table.gripper is None else table.gripper.to_gripper(),
                   baudrate=table.baudrate, retries=table.retries, late_budget=table.late_budget,
                   watchdog=table.watchdog, return_delay=table.return_delay, fast_sync_read=table.fast_sync_read,
                   latency_timer=table.latency_timer)


# --- the [driver] table's schema ----------------------------------------------------------------

class _Servo(Schema):
    """What every servo table has: bus ID, model, Homing Offset [rad of the shaft], speed limits."""

    id: int = Field(ge=0, le=252)
    model: str
    homing_offset: float = 0.0
    max_velocity: float = Field(1.0, ge=0.0)
    max_acceleration: float = Field(5.0, ge=0.0)

    @field_validator("model")
    @classmethod
    def _known_model(cls, name: str) -> str:
        if name not in MODELS:
            raise ValueError(f"a servo this driver knows ({', '.join(MODELS)})")
        return name

    @field_validator("homing_offset")
    @classmethod
    def _position_mode_offset(cls, value: float) -> float:
        limit = HOMING_OFFSET_POSITION_MODE
        if not -limit <= round(value / RAD_PER_COUNT) <= limit:
            raise ValueError(f"an offset within +-{limit * RAD_PER_COUNT:.4f} rad (in position mode the servo "
                             f"ignores offsets beyond +-{limit} counts; this is {round(value / RAD_PER_COUNT)})")
        return value

    @property
    def servo_model(self) -> Model:
        """The servo's model (its control table)."""
        return MODELS[self.model]

    @property
    def homing_counts(self) -> int:
        """Homing Offset [counts]."""
        return round(self.homing_offset / RAD_PER_COUNT)

    def speed_counts(self, shaft_per_unit: float) -> tuple[int, int]:
        """Velocity Limit (= Profile Velocity) and Profile Acceleration counts of max_velocity and max_acceleration,
        `shaft_per_unit` servo shaft radians per radian of the key (the gear ratio of a joint)."""
        return (velocity_counts(self.max_velocity * shaft_per_unit),
                acceleration_counts(self.max_acceleration * shaft_per_unit))

    def check_counts(self, key: str, counts: int, item: str, unit: str, si: str) -> None:
        """Refuse a SI value whose count falls outside 1..the item's high (0 would mean none, or no limit)."""
        high = self.servo_model[item].high
        if not 1 <= counts <= high:
            raise bad_value(f"1..{high} counts of {unit} ({si}; this is {counts})", getattr(self, key), key)

    def check_speeds(self, shaft_per_unit: float) -> None:
        """Refuse max_velocity or max_acceleration outside the servo's profile range."""
        velocity, acceleration = self.speed_counts(shaft_per_unit)
        self.check_counts("max_velocity", velocity, "Velocity Limit", "0.229 rpm",
                          "1 count is 0.02398 rad/s of the servo shaft")
        self.check_counts("max_acceleration", acceleration, "Profile Acceleration", "214.577 rpm^2",
                          "1 count is 0.3745 rad/s^2 of the servo shaft")

    def check_current(self, key: str) -> None:
        """Refuse a current [A] whose count falls outside the servo's Current Limit range."""
        self.check_counts(key, current_counts(getattr(self, key)), "Current Limit", "2.69 mA",
                          f"at most {self.servo_model.max_current:.3f} A")

    def servo(self, shaft_per_unit: float, current_limit: float, low: int, high: int, mode: int) -> Servo:
        """The counts the driver writes to this servo."""
        velocity, acceleration = self.speed_counts(shaft_per_unit)
        return Servo(self.id, self.servo_model, self.homing_counts, velocity, velocity, acceleration,
                     current_counts(current_limit), low, high, operating_mode=mode)


class _Joint(_Servo):
    """One [[driver.joints]] table: a servo with a name, the joint limits [rad], its gear and direction."""

    name: str = Field(min_length=1)
    lower: float
    upper: float
    gear_ratio: GearRatio = Fraction(1)
    invert_dir: bool = False
    current_limit: float | None = Field(None, ge=0.0)
    """[A]; None: the model's largest Current Limit."""

    @model_validator(mode="after")
    def _limits(self) -> Self:
        if not self.lower < self.upper:
            raise bad_value(f"a value below upper ({self.upper})", self.lower, "lower")
        for key, counts in zip(("lower", "upper"), self.position_limits(), strict=True):
            if not 0 <= counts <= COUNTS_PER_REV - 1:
                raise bad_value(f"a limit within one servo turn through gear_ratio {self.gear_ratio} (position "
                                f"mode covers 0..{COUNTS_PER_REV - 1} about the centre {CENTRE_COUNTS}; this is "
                                f"servo position {counts})", getattr(self, key), key)
        low, high = self.position_limits()
        if low > CENTRE_COUNTS or high < CENTRE_COUNTS:
            key = "lower" if low > CENTRE_COUNTS else "upper"
            raise bad_value("limits with joint zero between them", getattr(self, key), key)
        self.check_speeds(float(self.gear_ratio))
        if self.current_limit is not None:
            self.check_current("current_limit")
        return self

    @property
    def amperes(self) -> float:
        """The Current Limit [A]."""
        return self.servo_model.max_current if self.current_limit is None else self.current_limit

    def position_limits(self) -> tuple[int, int]:
        """Min/Max Position Limit [counts]: inside [lower, upper] (ceil/floor) through the gear and direction."""
        sign = -1 if self.invert_dir else 1
        per_count = RAD_PER_COUNT / float(self.gear_ratio)
        ends = sorted((CENTRE_COUNTS + sign * self.lower / per_count, CENTRE_COUNTS + sign * self.upper / per_count))
        return math.ceil(ends[0] - 1e-9), math.floor(ends[1] + 1e-9)

    def to_joint(self) -> ServoJoint:
        low, high = self.position_limits()
        servo = self.servo(float(self.gear_ratio), self.amperes, low, high, OPERATING_MODE_POSITION)
        return ServoJoint(name=self.name, lower=self.lower, upper=self.upper, gear=self.gear_ratio,
                          invert_dir=self.invert_dir, homing_offset=self.homing_offset,
                          max_velocity=self.max_velocity, max_acceleration=self.max_acceleration,
                          current_limit=self.amperes, servo=servo)


class _Gripper(_Servo):
    """The [driver.gripper] table: a servo, the shaft angles [rad from its centre] of the open and closed jaw,
    and the squeeze current [A]."""

    open: float
    closed: float
    grasp_current: float = Field(ge=0.0)
    current_limit: float | None = Field(None, ge=0.0)
    """[A]; None: grasp_current."""

    @model_validator(mode="after")
    def _jaw(self) -> Self:
        self.check_speeds(1.0)
        self.check_current("grasp_current")
        if self.current_limit is not None:
            self.check_current("current_limit")
            if current_counts(self.grasp_current) > current_counts(self.current_limit):
                raise bad_value(f"a current <= current_limit ({self.current_limit} A)", self.grasp_current,
                                "grasp_current")
        for key in ("open", "closed"):
            counts = position_counts(getattr(self, key))
            if not 0 <= counts <= COUNTS_PER_REV - 1:
                raise bad_value(f"an angle within +-pi of the centre (position mode covers 0..{COUNTS_PER_REV - 1}; "
                                f"this is servo position {counts})", getattr(self, key), key)
        if position_counts(self.open) == position_counts(self.closed):
            raise bad_value(f"a value at least one count ({RAD_PER_COUNT:.6g} rad) from open ({self.open})",
                            self.closed, "closed")
        return self

    def to_gripper(self) -> ServoGripper:
        amperes = self.grasp_current if self.current_limit is None else self.current_limit
        ends = (position_counts(self.open), position_counts(self.closed))
        servo = self.servo(1.0, amperes, min(ends), max(ends), OPERATING_MODE_CURRENT_POSITION)
        return ServoGripper(open=self.open, closed=self.closed, max_velocity=self.max_velocity,
                            max_acceleration=self.max_acceleration, grasp_current=self.grasp_current,
                            current_limit=amperes, homing_offset=self.homing_offset, servo=servo)


class _Entry(Schema):
    """The [driver] table of a Dynamixel bench."""

    driver: str = "dynamixel"
    baudrate: int = 1_000_000
    retries: int = Field(2, ge=0, le=20)
    late_budget: int = Field(5, ge=0, le=10_000)
    """Late periods in a row before a DeviceTimeout: each is a Sync Read whose 1 + retries tries all failed
    (about 0.1 s with the 16 ms latency timer), so 5 is about the 0.5 s Bus Watchdog."""
    watchdog: float = Field(0.5, ge=0.0, le=127 * WATCHDOG_UNIT)
    return_delay: float = Field(0.0, ge=0.0, le=254 * RETURN_DELAY_UNIT)
    fast_sync_read: bool = True
    latency_timer: float = Field(0.016, ge=0.0, le=0.1)
    joints: list[_Joint] = Field(min_length=1)
    gripper: _Gripper | None = None

    @field_validator("baudrate")
    @classmethod
    def _dynamixel_rate(cls, value: int) -> int:
        if value not in BAUD_RATES.values():
            raise ValueError(f"a Dynamixel baud rate ({', '.join(str(b) for b in BAUD_RATES.values())})")
        return value

    @field_validator("watchdog")
    @classmethod
    def _watchdog_unit(cls, value: float) -> float:
        if 0 < value < WATCHDOG_UNIT:
            raise ValueError(f"0 (off) or at least the Bus Watchdog's {WATCHDOG_UNIT} s unit")
        return value

    @model_validator(mode="after")
    def _one_bus(self) -> Self:
        names = [j.name for j in self.joints]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise bad_value("a name no other joint has", name, "joints", i, "name")
            if name == GRIPPER_NAME and self.gripper is not None:
                raise bad_value(f"a name other than {GRIPPER_NAME!r} (there is a gripper)", name, "joints", i, "name")
        servos: list[tuple[tuple[str | int, ...], int]] = [(("joints", i), j.id) for i, j in enumerate(self.joints)]
        if self.gripper is not None:
            servos.append((("gripper",), self.gripper.id))
        seen: set[int] = set()
        for where, servo_id in servos:
            if servo_id in seen:
                raise bad_value("an ID no other servo on the bus has", servo_id, *where, "id")
            seen.add(servo_id)
        return self


__all__ = ["GRIPPER_NAME", "DynamixelConfig", "Servo", "ServoGripper", "ServoJoint"]
