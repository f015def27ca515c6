"""numpy's answer for one number or a few, computed on Python floats, to the bit.

A control period works on a handful of numbers (a 5-joint vector, one error magnitude), where a
numpy call costs a microsecond or more of overhead for nanoseconds of arithmetic. +, -, *, / and
comparisons round the same on floats as in numpy's elementwise loops (IEEE 754 double), so the
laws may compute on floats; what is not the same everywhere stays numpy's: transcendental
functions (numpy's sin need not be math.sin) and how np.clip breaks a tie between zeros of opposite
sign (it depends on whether the bounds are scalars or arrays), which `clip_float` hands to np.clip.
"""

from __future__ import annotations

import numpy as np


def clip_float(x: float, lo: float, hi: float) -> float:
    """np.clip(x, lo, hi) of one float (not NaN; lo <= hi), as a float with np.clip's sign of zero."""
    if (x == 0.0 and (lo == 0.0 or hi == 0.0)) or (lo == 0.0 and hi == 0.0):
        return float(np.clip(x, lo, hi))  # a tie of zeros: the sign is np.clip's choice
    return lo if x < lo else hi if x > hi else x


def clip_floats(values: list[float], lo: list[float], hi: list[float]) -> list[float] | None:
    """np.clip(values, lo, hi) element by element (bound arrays; none NaN, lo <= hi), or None when a bound
    is zero (a tie of zeros could then make the sign np.clip's choice: the caller calls np.clip)."""
    if 0.0 in lo or 0.0 in hi:
        return None
    return [a if x < a else b if x > b else x for x, a, b in zip(values, lo, hi, strict=True)]
