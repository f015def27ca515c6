"""The one place where radians meet a CiA 402 drive's increments.

A joint (or the gripper's jaw drive) turns `gear_ratio` motor revolutions per revolution of its
output, and the motor's encoder counts `counts_per_rev` increments per motor revolution, so

    angle [rad] = sign x increments x 2 pi / (counts_per_rev x gear_ratio)      sign = -1 with invert_dir

(docs/can_arm_profile.md section 8); 0 increments is the joint's zero (the drive is homed).
Velocities (0x606C, 0x607F, 0x6081) and accelerations (0x60C5, 0x6085) scale the same way per second.
`Scale` is one drive's conversion, `Scales` the same for every joint at once (numpy, for the
per-period path); nothing else in the driver converts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Scale:
    """Increments per output revolution (`counts_per_rev` x `gear`) and the direction of one drive."""

    counts_per_rev: int
    gear: Fraction
    invert_dir: bool = False

    @cached_property
    def sign(self) -> int:
        """+1, or -1 with invert_dir."""
        return -1 if self.invert_dir else 1

    @cached_property
    def rad_per_increment(self) -> float:
        """Output angle of one increment [rad]: the joint's resolution."""
        return float(2 * math.pi / (self.counts_per_rev * self.gear))

    def increments(self, angle: float) -> int:
        """The whole increments nearest to `angle` [rad] (round half to even)."""
        return round(self.sign * angle / self.rad_per_increment)

    def exact_increments(self, angle: float) -> float:
        """`angle` [rad] in (fractional) increments."""
        return self.sign * angle / self.rad_per_increment

    def angle(self, increments: int | float) -> float:
        """The angle [rad] of a position in increments."""
        return self.sign * increments * self.rad_per_increment

    def rate(self, value: float) -> float:
        """A speed [rad/s] or acceleration [rad/s^2] as a magnitude in increments/s (or /s^2), unrounded."""
        return abs(value) / self.rad_per_increment

    def limits(self, lower: float, upper: float) -> tuple[int, int]:
        """Whole increments (min, max) inside [lower, upper] [rad] through the direction (0x607D)."""
        ends = sorted((self.exact_increments(lower), self.exact_increments(upper)))
        return math.ceil(ends[0] - 1e-9), math.floor(ends[1] + 1e-9)


class Scales:
    """`Scale` for several drives at once: arrays of angles [rad] <-> arrays of increments."""

    def __init__(self, scales: Sequence[Scale]) -> None:
        self._factor = np.array([s.sign * s.rad_per_increment for s in scales], dtype=float)
        self.resolution = np.array([s.rad_per_increment for s in scales], dtype=float)

    def increments(self, angles: np.ndarray) -> np.ndarray:
        """The whole increments nearest to each angle (round half to even), int64."""
        return np.rint(np.asarray(angles, dtype=float) / self._factor).astype(np.int64)

    def angles(self, increments: np.ndarray) -> np.ndarray:
        """Angles [rad] of positions [increments] (or rad/s of increments/s)."""
        return np.asarray(increments, dtype=float) * self._factor


__all__ = ["Scale", "Scales"]
