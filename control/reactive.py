"""Reactive S-functions of Tsai et al. 2015: error magnitude in, speed out (eqs. 6-7, Table V).

A reactive function maps the magnitude of an error (pixels, metres or radians) to a speed
(m/s or rad/s) without an interaction matrix. Two forms:

- ideal (eq. 6): a raised cosine from 0 at e = 0 to s_max at e = e_max, s_max beyond. Smooth,
  bounded, with 0 <= df/de <= 0.5 pi s_max / e_max, but a quantising drive truncates its small
  outputs to zero and leaves a steady-state error.
- hardware-aware (eq. 7): 0 inside the dead band [0, epsilon], the minimum valid speed s_min on
  (epsilon, e_min], the raised cosine from s_min to s_max on (e_min, e_max], s_max beyond. It is
  continuous at e_min and e_max and jumps from 0 to s_min at epsilon, by design: the commanded
  speed never falls below what the drive can execute until the error is within epsilon.

Inputs are magnitudes (>= 0); the direction is applied by the laws in `control.reactive_laws`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from control.scalar_math import clip_float

__all__ = [
    "TABLE_V_F1",
    "TABLE_V_F1_IDEAL",
    "TABLE_V_F2",
    "TABLE_V_F3",
    "ReactiveFunction",
    "ReactiveKind",
    "ReactiveParams",
    "hardware_aware_s",
    "ideal_s",
]

ReactiveKind = Literal["ideal", "hardware_aware"]


@dataclass(frozen=True)
class ReactiveParams:
    """Parameters of a reactive function, in the units of its error and its speed.

    `e_max` error at which the speed saturates, `s_max` the saturated speed, `epsilon` the dead
    band (hardware-aware form; for the ideal form only a convergence tolerance), `e_min` the end of
    the constant `s_min` band. The ideal form (eq. 6) uses only `e_max` and `s_max`.

    Always checked: all finite, e_max > 0, s_max > 0, 0 <= s_min <= s_max, 0 <= epsilon < e_max,
    0 <= e_min < e_max, and epsilon < e_min whenever e_min > 0. The hardware-aware form further
    needs e_min > 0 (see `check_hardware_aware`).
    """

    e_max: float
    s_max: float
    epsilon: float = 0.0
    e_min: float = 0.0
    s_min: float = 0.0

    def __post_init__(self) -> None:
        values = {"e_max": self.e_max, "s_max": self.s_max, "epsilon": self.epsilon, "e_min": self.e_min,
                  "s_min": self.s_min}
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f"ReactiveParams: {name} must be finite, got {value!r}")
        if self.e_max <= 0.0:
            raise ValueError(f"ReactiveParams: e_max must be positive, got {self.e_max!r}")
        if self.s_max <= 0.0:
            raise ValueError(f"ReactiveParams: s_max must be positive, got {self.s_max!r}")
        if not 0.0 <= self.s_min <= self.s_max:
            raise ValueError(f"ReactiveParams: need 0 <= s_min <= s_max, got s_min={self.s_min!r}, "
                             f"s_max={self.s_max!r}")
        if not 0.0 <= self.epsilon < self.e_max:
            raise ValueError(f"ReactiveParams: need 0 <= epsilon < e_max, got epsilon={self.epsilon!r}, "
                             f"e_max={self.e_max!r}")
        if not 0.0 <= self.e_min < self.e_max:
            raise ValueError(f"ReactiveParams: need 0 <= e_min < e_max, got e_min={self.e_min!r}, "
                             f"e_max={self.e_max!r}")
        if self.e_min > 0.0 and not self.epsilon < self.e_min:
            raise ValueError(f"ReactiveParams: need 0 <= epsilon < e_min < e_max (the s_min band would be "
                             f"empty), got epsilon={self.epsilon!r}, e_min={self.e_min!r}")

    def check_hardware_aware(self) -> None:
        """Raise ValueError unless 0 <= epsilon < e_min < e_max (the form eq. 7 needs)."""
        if not 0.0 <= self.epsilon < self.e_min < self.e_max:
            raise ValueError(f"hardware-aware reactive function needs 0 <= epsilon < e_min < e_max, got "
                             f"epsilon={self.epsilon!r}, e_min={self.e_min!r}, e_max={self.e_max!r}")


# Table V of Tsai et al. 2015 in SI units (errors in px, m or rad; speeds in m/s or rad/s).
# The ideal f1 lists epsilon = 3 px: eq. 6 has no dead band, so that value is only the
# convergence tolerance (see ReactiveFunction.converged), never used inside eq. 6.
TABLE_V_F1_IDEAL = ReactiveParams(e_max=80.0, s_max=0.17, epsilon=3.0)
# Table V prints e_min = "2 pixel" for the hardware-aware f1, below epsilon = 3 px, which would
# leave the s_min band empty; the text's own example (Section IV) uses e_min = 20, taken here.
TABLE_V_F1 = ReactiveParams(e_max=80.0, s_max=0.17, epsilon=3.0, e_min=20.0, s_min=0.02)
TABLE_V_F2 = ReactiveParams(e_max=0.08, s_max=0.25, epsilon=0.005, e_min=0.01, s_min=0.02)
TABLE_V_F3 = ReactiveParams(e_max=math.radians(25.0), s_max=0.15, epsilon=math.radians(1.5),
                            e_min=math.radians(5.0), s_min=0.025)


def _as_magnitude(e: float | np.ndarray) -> np.ndarray:
    arr = np.asarray(e, dtype=float)
    if np.isnan(arr).any():
        raise ValueError("reactive function: error magnitude is NaN")
    if (arr < 0.0).any():
        raise ValueError(f"reactive function: error magnitude must be >= 0, got min {float(np.min(arr))!r}")
    return arr


def _scalar_magnitude(e: float) -> float:
    """`_as_magnitude` of one float: the same checks and messages, without an array."""
    if math.isnan(e):
        raise ValueError("reactive function: error magnitude is NaN")
    if e < 0.0:
        raise ValueError(f"reactive function: error magnitude must be >= 0, got min {float(e)!r}")
    return e


def _rise_scalar(x: float) -> float:
    """`_rise` of one float: numpy's sine (not math.sin, which may round differently), the same product."""
    s = np.sin(0.5 * np.pi * x)
    return float(s * s)


def _rise(x: np.ndarray) -> np.ndarray:
    """(cos(pi (x - 1)) + 1) / 2 for x in [0, 1], written as sin^2(pi x / 2).

    The two are the same function; the sine form is exactly 0 at x = 0 and 1 at x = 1 and does
    not lose precision to cancellation for small x.
    """
    s = np.sin(0.5 * np.pi * x)
    return s * s  # a product, not ** 2: numpy's scalar power can differ from its array power by an ulp


@overload
def ideal_s(e: float, p: ReactiveParams) -> float: ...
@overload
def ideal_s(e: np.ndarray, p: ReactiveParams) -> np.ndarray: ...
def ideal_s(e: float | np.ndarray, p: ReactiveParams) -> float | np.ndarray:
    """Ideal S-function, eq. 6: s_max/2 (cos(pi (e/e_max - 1)) + 1) on [0, e_max], s_max beyond.

    `e` is an error magnitude (>= 0; NaN or negative raise ValueError); scalar in, float out,
    arrays element-wise. Only e_max and s_max are used: eq. 6 has no dead band.
    """
    if isinstance(e, float):  # one error: the same operations on the float (see `_scalar_magnitude`)
        x = _scalar_magnitude(e) / p.e_max
        x = 1.0 if x > 1.0 else x  # np.minimum(x, 1.0), x not NaN
        out = p.s_max * _rise_scalar(x)
        return float(p.s_max if out > p.s_max else out)
    arr = _as_magnitude(e)
    x = np.minimum(arr / p.e_max, 1.0)
    out = np.minimum(p.s_max * _rise(x), p.s_max)
    return float(out) if out.ndim == 0 else out


@overload
def hardware_aware_s(e: float, p: ReactiveParams) -> float: ...
@overload
def hardware_aware_s(e: np.ndarray, p: ReactiveParams) -> np.ndarray: ...
def hardware_aware_s(e: float | np.ndarray, p: ReactiveParams) -> float | np.ndarray:
    """Hardware-aware S-function, eq. 7.

    0 on [0, epsilon], s_min on (epsilon, e_min], (s_max - s_min)/2 (cos(pi ((e - e_min)/(e_max -
    e_min) - 1)) + 1) + s_min on (e_min, e_max], s_max beyond. Needs 0 <= epsilon < e_min < e_max.
    Scalar in, float out; arrays element-wise.
    """
    p.check_hardware_aware()
    if isinstance(e, float):  # one error: the branches of the np.where below, on the float
        return _hardware_aware_float(e, p)
    arr = _as_magnitude(e)
    x = np.clip((arr - p.e_min) / (p.e_max - p.e_min), 0.0, 1.0)
    ramp = np.clip((p.s_max - p.s_min) * _rise(x) + p.s_min, p.s_min, p.s_max)
    ramp = np.where(arr >= p.e_max, p.s_max, ramp)  # exactly s_max from e_max on, whatever the rounding
    out = np.where(arr <= p.epsilon, 0.0, np.where(arr <= p.e_min, p.s_min, ramp))
    return float(out) if out.ndim == 0 else out


def _hardware_aware_float(e: float, p: ReactiveParams) -> float:
    """`hardware_aware_s` of one float, `p` already checked (`check_hardware_aware`)."""
    m = _scalar_magnitude(e)
    if m <= p.epsilon:
        return 0.0
    if m <= p.e_min:
        return float(p.s_min)
    if m >= p.e_max:
        return float(p.s_max)
    x = clip_float((m - p.e_min) / (p.e_max - p.e_min), 0.0, 1.0)
    return float(clip_float((p.s_max - p.s_min) * _rise_scalar(x) + p.s_min, p.s_min, p.s_max))


@dataclass(frozen=True)
class ReactiveFunction:
    """A reactive function chosen by name: "ideal" (eq. 6) or "hardware_aware" (eq. 7).

    Calling it maps an error magnitude to a speed. `converged(e)` says whether the error is within
    `params.epsilon`, the tolerance at which a task stage is done (for the ideal form that is the
    only use of epsilon).
    """

    kind: ReactiveKind
    params: ReactiveParams

    def __post_init__(self) -> None:
        if self.kind == "hardware_aware":
            self.params.check_hardware_aware()
        elif self.kind != "ideal":
            raise ValueError(f"ReactiveFunction: kind must be 'ideal' or 'hardware_aware', got {self.kind!r}")

    @overload
    def __call__(self, e: float) -> float: ...
    @overload
    def __call__(self, e: np.ndarray) -> np.ndarray: ...
    def __call__(self, e: float | np.ndarray) -> float | np.ndarray:
        """Speed for error magnitude `e` (>= 0)."""
        if isinstance(e, float) and self.kind == "hardware_aware":  # params checked at construction (frozen)
            return _hardware_aware_float(e, self.params)
        if self.kind == "ideal":
            return ideal_s(e, self.params)
        return hardware_aware_s(e, self.params)

    def with_speed_floor(self, floor: float) -> ReactiveFunction:
        """This function with its s_min raised to at least `floor` (hardware-aware form only).

        Tsai's s_min exists to beat the hardware's velocity quantisation: below the slowest speed
        the arm can move at (a stepper's start rate, a servo's one count per period), a command
        is truncated to zero and the arm stalls short of the dead band. Table V's s_min is tuned
        for the stepper card; an arm that quantises coarser needs the floor raised. The ideal form
        (eq. 6) has no s_min and is returned unchanged: it is meant to show that stall.
        """
        if self.kind != "hardware_aware" or floor <= self.params.s_min:
            return self
        p = self.params
        return ReactiveFunction(self.kind, ReactiveParams(e_max=p.e_max, s_max=max(p.s_max, floor), epsilon=p.epsilon,
                                                          e_min=p.e_min, s_min=floor))

    def converged(self, e: float) -> bool:
        """True when the error magnitude `e` is within the tolerance epsilon."""
        if isinstance(e, float):
            return _scalar_magnitude(e) <= self.params.epsilon
        return float(_as_magnitude(e)) <= self.params.epsilon
