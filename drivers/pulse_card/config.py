"""Configuration of a pulse-card arm: SI in, the card's step units out.

A configuration entry (a TOML table or a dict) names every joint with its limits and its
drive train, and optionally a parallel-jaw gripper (`gripper`: a drive train plus the axis
angles of the open and the closed jaw); this module validates it (the pydantic schema at the
end, one-line errors that name the key) and converts it into the card's AXIS_CONFIG values.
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
from drivers.errors import ConfigError
from drivers.jaw import jaw_closure, jaw_position
from drivers.link_health import DEFAULT_LATE_BUDGET
from drivers.pulse_card.wire import AxisConfig


@dataclass(frozen=True)
class StepperJoint:
    """One stepper-driven joint, SI units; `steps_per_joint_rev` fixes the step angle."""

    name: str
    lower: float
    upper: float
    steps_per_rev: int
    microsteps: int
    gear: Fraction
    invert_dir: bool
    max_velocity: float
    max_acceleration: float
    min_velocity: float
    stall_tolerance: float
    home: float
    soft_limits: bool

    @property
    def steps_per_joint_rev(self) -> Fraction:
        """Microsteps per joint revolution."""
        return self.steps_per_rev * self.microsteps * self.gear

    @cached_property
    def step_angle(self) -> float:
        """Joint angle of one step [rad]."""
        return float(2 * math.pi / self.steps_per_joint_rev)

    def to_steps(self, angle: float) -> float:
        """Angle [rad] to (fractional) steps from the home position."""
        return (angle - self.home) / self.step_angle

    def to_angle(self, steps: int) -> float:
        """Step counter to angle [rad]: exactly home + steps x step angle."""
        return self.home + steps * self.step_angle

    def axis_config(self, axis: int) -> AxisConfig:
        """The card's AXIS_CONFIG for this joint on `axis`."""
        q = self.step_angle
        if self.soft_limits:
            # Inside the joint limits: ceil/floor keep the soft limit within [lower, upper].
            limit_min = math.ceil(self.to_steps(self.lower) - 1e-9)
            limit_max = math.floor(self.to_steps(self.upper) + 1e-9)
        else:
            limit_min = limit_max = 0
        return AxisConfig(
            axis=axis,
            invert_dir=self.invert_dir,
            steps_per_rev=self.steps_per_rev,
            microsteps=self.microsteps,
            gear_num=self.gear.numerator,
            gear_den=self.gear.denominator,
            max_rate=max(1, round(self.max_velocity / q)),
            max_accel=max(1, round(self.max_acceleration / q)),
            min_rate=round(self.min_velocity / q),
            stall_threshold=round(self.stall_tolerance / q),
            limit_min=limit_min,
            limit_max=limit_max,
        )


GRIPPER_AXIS_NAME = "gripper"
"""The gripper's axis name in fault messages and descriptions (no joint may take it)."""


@dataclass(frozen=True)
class StepperGripper:
    """A stepper-driven parallel-jaw gripper: its axis, and the axis angles [rad] of the open and closed jaw.

    `axis` is the drive as a joint named "gripper" whose limits are the jaw travel (the card
    enforces them as soft limits) and whose counter 0 is angle 0. Closure, 0.0 open .. 1.0 closed,
    maps linearly onto the whole steps between the ends of travel, so 0.0 and 1.0 are exact.
    """

    axis: StepperJoint
    open: float
    closed: float

    @cached_property
    def open_steps(self) -> int:
        """Step counter of the fully open jaw (the travel end rounded inward, like the soft limit)."""
        return self.travel_steps[0] if self.open < self.closed else self.travel_steps[1]

    @cached_property
    def closed_steps(self) -> int:
        """Step counter of the fully closed jaw."""
        return self.travel_steps[1] if self.open < self.closed else self.travel_steps[0]

    @cached_property
    def travel_steps(self) -> tuple[int, int]:
        """The jaw travel (low, high) in whole steps inside [open, closed]: the card's soft limits."""
        cfg = self.axis.axis_config(0)
        return cfg.limit_min, cfg.limit_max

    def target_steps(self, closure: float) -> int:
        """Absolute step target of a closure in [0, 1] (round half to even)."""
        return jaw_position(self.open_steps, self.closed_steps, closure)

    def closure(self, steps: int) -> float:
        """Closure of a step counter: 0.0 at the open end, 1.0 at the closed end."""
        return jaw_closure(self.open_steps, self.closed_steps, steps, clip=False)


@dataclass(frozen=True)
class PulseCardConfig:
    """Everything the pulse-card driver needs besides the device string."""

    joints: tuple[StepperJoint, ...]
    baudrate: int = 1_000_000
    reply_timeout: float = 0.05
    retries: int = 3
    late_budget: int = DEFAULT_LATE_BUDGET
    watchdog: float = 0.5
    zero_on_configure: bool = False
    gripper: StepperGripper | None = None

    @property
    def n_axes(self) -> int:
        """Card axes the arm uses: one per joint, then the gripper's."""
        return len(self.joints) + (self.gripper is not None)

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Name of each card axis, in axis order: the joints, then "gripper"."""
        return tuple(j.name for j in self.joints) + ((GRIPPER_AXIS_NAME,) if self.gripper is not None else ())

    def axis_configs(self) -> list[AxisConfig]:
        """AXIS_CONFIG of every card axis, in axis order (the gripper's is axis n_joints)."""
        drives = [*self.joints, *([self.gripper.axis] if self.gripper is not None else [])]
        return [d.axis_config(i) for i, d in enumerate(drives)]

    @classmethod
    def from_mapping(cls, entry: Mapping[str, Any], source: str = "driver config") -> PulseCardConfig:
        """Validate a config entry; raises ConfigError naming `source`, the key and the problem (one line)."""
        try:
            table = _Entry.model_validate(entry)
        except ValidationError as exc:
            raise ConfigError(source, error_line(exc, model=_Entry)) from None
        return cls(joints=tuple(j.to_joint() for j in table.joints),
                   gripper=None if table.gripper is None else table.gripper.to_gripper(),
                   baudrate=table.baudrate, reply_timeout=table.reply_timeout, retries=table.retries,
                   late_budget=table.late_budget, watchdog=table.watchdog, zero_on_configure=table.zero_on_configure)


# --- the [driver] table's schema ----------------------------------------------------------------

MAX_AXES = 8
"""Axes the card drives: the joints and the gripper's."""


class _DriveTrain(Schema):
    """The stepper keys a joint and the gripper share."""

    steps_per_rev: int = Field(200, ge=1, le=65535)
    microsteps: int = Field(8, ge=1, le=256)
    gear_ratio: GearRatio = Fraction(1)
    invert_dir: bool = False
    max_velocity: float = Field(1.0, ge=1e-6)
    max_acceleration: float = Field(5.0, ge=1e-6)
    min_velocity: float = Field(0.0, ge=0.0)
    stall_tolerance: float = Field(0.0, ge=0.0)

    @field_validator("microsteps")
    @classmethod
    def _power_of_two(cls, value: int) -> int:
        if value & (value - 1):
            raise ValueError("a power of two")
        return value

    @field_validator("gear_ratio")
    @classmethod
    def _card_terms(cls, gear: Fraction) -> Fraction:
        if gear.numerator > 65535 or gear.denominator > 65535:
            raise ValueError("a gear ratio whose terms are at most 65535 (the card's 16-bit registers)")
        return gear

    @model_validator(mode="after")
    def _start_rate(self) -> Self:
        if self.min_velocity > self.max_velocity:
            raise bad_value(f"a value <= max_velocity ({self.max_velocity})", self.min_velocity, "min_velocity")
        return self

    def drive_train(self) -> dict[str, Any]:
        """The drive train as StepperJoint fields."""
        return {"steps_per_rev": self.steps_per_rev, "microsteps": self.microsteps, "gear": self.gear_ratio,
                "invert_dir": self.invert_dir, "max_velocity": self.max_velocity,
                "max_acceleration": self.max_acceleration, "min_velocity": self.min_velocity,
                "stall_tolerance": self.stall_tolerance}


class _Joint(_DriveTrain):
    """One [[driver.joints]] table: a name, the joint limits [rad] and home [rad], its drive train."""

    name: str = Field(min_length=1)
    lower: float
    upper: float
    home: float = 0.0
    soft_limits: bool = True

    @model_validator(mode="after")
    def _limits(self) -> Self:
        if not self.lower < self.upper:
            raise bad_value(f"a value below upper ({self.upper})", self.lower, "lower")
        if not self.lower <= self.home <= self.upper:
            raise bad_value(f"a value within [lower, upper] = [{self.lower}, {self.upper}]", self.home, "home")
        return self

    def to_joint(self) -> StepperJoint:
        return StepperJoint(name=self.name, lower=self.lower, upper=self.upper, **self.drive_train(),
                            home=self.home, soft_limits=self.soft_limits)


class _Gripper(_DriveTrain):
    """The [driver.gripper] table: the axis angles [rad] of the open and closed jaw, its drive train."""

    open: float
    closed: float

    @model_validator(mode="after")
    def _travel(self) -> Self:
        if self.open == self.closed:
            raise bad_value(f"a value other than open ({self.open})", self.closed, "closed")
        gripper = self.to_gripper()
        lo, hi = gripper.travel_steps
        if lo >= hi:
            raise bad_value(f"a value at least one step ({gripper.axis.step_angle:.6g} rad) from open ({self.open})",
                            self.closed, "closed")
        return self

    def to_gripper(self) -> StepperGripper:
        axis = StepperJoint(name=GRIPPER_AXIS_NAME, lower=min(self.open, self.closed),
                            upper=max(self.open, self.closed), **self.drive_train(), home=0.0, soft_limits=True)
        return StepperGripper(axis, self.open, self.closed)


class _Entry(Schema):
    """The [driver] table of a pulse-card bench."""

    driver: str = "pulse_card"
    baudrate: int = Field(1_000_000, ge=1200, le=2**31 - 1)
    reply_timeout: float = Field(0.05, ge=1e-3, le=5.0)
    retries: int = Field(3, ge=0, le=20)
    late_budget: int = Field(DEFAULT_LATE_BUDGET, ge=0, le=10_000)
    watchdog: float = Field(0.5, ge=0.0, le=65.0)
    zero_on_configure: bool = False
    joints: list[_Joint] = Field(min_length=1)
    gripper: _Gripper | None = None

    @model_validator(mode="after")
    def _axes(self) -> Self:
        joints = MAX_AXES - (self.gripper is not None)
        if len(self.joints) > joints:
            with_gripper = " besides the gripper" if self.gripper is not None else ""
            raise bad_value(f"at most {joints} joints{with_gripper} (the card drives {MAX_AXES} axes)",
                            len(self.joints), "joints")
        names = [j.name for j in self.joints]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise bad_value("a name no other joint has", name, "joints", i, "name")
            if name == GRIPPER_AXIS_NAME and self.gripper is not None:
                raise bad_value(f"a name other than {GRIPPER_AXIS_NAME!r} (the gripper's axis)", name,
                                "joints", i, "name")
        return self
