"""numpy's answers for a few floats, computed on floats (control/scalar_math.py), to the bit."""

from __future__ import annotations

import itertools

import numpy as np

from control.scalar_math import clip_float, clip_floats

_VALUES = (-0.0, 0.0, -1.5, 1.5, 2.0, -2.0, 5e-324, -5e-324, 1e308, -np.inf, np.inf)


def _bits(values: object) -> bytes:
    return np.asarray(values, dtype=np.float64).tobytes()


def test_clip_float_is_np_clip_with_scalar_bounds() -> None:
    for x, lo, hi in itertools.product(_VALUES, repeat=3):
        if lo <= hi:
            assert _bits(clip_float(x, lo, hi)) == _bits(np.clip(x, lo, hi)), (x, lo, hi)


def test_clip_floats_is_np_clip_with_bound_arrays() -> None:
    """Element by element as np.clip of arrays; None (the caller's np.clip) wherever a bound is zero."""
    for x, lo, hi in itertools.product(_VALUES, repeat=3):
        if lo > hi:
            continue
        out = clip_floats([x, 0.5], [lo, -1.0], [hi, 1.0])
        if lo == 0.0 or hi == 0.0:
            assert out is None
        else:
            assert out is not None
            assert _bits(out) == _bits(np.clip(np.array([x, 0.5]), np.array([lo, -1.0]), np.array([hi, 1.0])))
