"""One axis of an emulated drive, advanced one interpolation period Ti per SYNC (profile section 5).

The drive's position demand moves toward its target with its velocity limited to the max profile
velocity and its change of velocity per period to the max acceleration x Ti. A target that obeys
those limits (a master's trajectory) is therefore followed exactly, period by period; a target
that jumps is approached at the limits and, while it holds still, braked for so that the demand
stops on it (the largest speed from which steps of max acceleration x Ti stop within the distance
left, `braking_speed`) instead of overshooting. Quick stop and fault reaction decelerate at 0x6085.

The shaft (`position`, the ground truth) is the demand unless the axis is blocked, when it stays
put. The encoder quantises: the position actual value is the shaft rounded to whole increments;
the velocity actual value is the shaft's change over Ti, rounded (the demand's, unless blocked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def quantise(x: float) -> int:
    """`x` rounded to a whole increment (halves away from zero, the same on every machine)."""
    return math.floor(x + 0.5) if x >= 0 else -math.floor(-x + 0.5)


def braking_speed(distance: float, acceleration: float, ti: float) -> float:
    """The largest speed [increments/s] from which this period's step and then steps slowing by
    `acceleration` x Ti each stop within `distance` increments.

    With n = floor(v / (a Ti)) slowing steps, the distance covered is D(v) = v Ti (n + 1) - a Ti^2 n
    (n + 1) / 2, continuous and increasing in v, and D(v) - v Ti = D(v - a Ti): a drive that moves at
    this speed each period follows the plan exactly and arrives on the target, without overshoot.
    """
    e, step = abs(distance), acceleration * ti
    if step <= 0 or e == 0:
        return 0.0
    guess = acceleration * (math.sqrt(ti * ti / 4 + 2 * e / acceleration) - ti / 2)
    n0 = int(guess // step)
    for n in range(max(0, n0 - 2), n0 + 3):
        v = (e + step * ti * n * (n + 1) / 2) / (ti * (n + 1))
        if n * step <= v * (1 + 1e-12) and v < (n + 1) * step * (1 + 1e-12):
            return v
    return guess


@dataclass
class Axis:
    """The shaft and the drive's demand, in increments (floats) and increments/s."""

    position: float = 0.0
    """The shaft's true position (unquantised)."""
    demand: float = 0.0
    velocity: float = 0.0
    """The demand's velocity of the last period."""
    shaft_velocity: float = 0.0
    """The shaft's velocity of the last period."""
    blocked: bool = False
    """An obstruction: the shaft does not move while the demand goes on."""

    @property
    def actual(self) -> int:
        """The position actual value (0x6064): the encoder's count."""
        return quantise(self.position)

    @property
    def actual_velocity(self) -> int:
        """The velocity actual value (0x606C)."""
        return quantise(self.shaft_velocity)

    def release(self) -> None:
        """The drive lets go (power stage off or not controlling): the demand is the shaft, at rest."""
        self.demand = self.position
        self.velocity = 0.0
        self.shaft_velocity = 0.0

    def _move(self, velocity: float, ti: float, exact: float | None = None) -> None:
        before = self.position
        self.velocity = velocity
        self.demand = exact if exact is not None else self.demand + velocity * ti
        if not self.blocked:
            self.position = self.demand
        self.shaft_velocity = (self.position - before) / ti

    def follow(self, target: float, ti: float, max_velocity: float, max_acceleration: float, *,
               brake: bool) -> None:
        """One period toward `target` within the limits; `brake`: plan to stop on it (it holds still)."""
        error = target - self.demand
        wanted = error / ti
        if brake:
            wanted = math.copysign(min(abs(wanted), braking_speed(error, max_acceleration, ti)), error)
        wanted = max(-max_velocity, min(max_velocity, wanted))
        step = max_acceleration * ti
        velocity = max(self.velocity - step, min(self.velocity + step, wanted))
        exact = target if abs(velocity * ti - error) <= 1e-9 * max(1.0, abs(error)) else None
        self._move(velocity, ti, exact)

    def decelerate(self, deceleration: float, ti: float) -> bool:
        """One period of braking at `deceleration`; True once at rest."""
        step = deceleration * ti
        velocity = 0.0 if abs(self.velocity) <= step else self.velocity - math.copysign(step, self.velocity)
        self._move(velocity, ti)
        return velocity == 0.0

    def hold(self, ti: float) -> None:
        """One period standing still where the demand is (an enabled drive with no mode)."""
        self._move(0.0, ti, self.demand)
