"""Joint-space safety helpers: clamp joint targets to their limits and bound the step per period.

Pure functions on joint vectors [rad] (or [m] for a prismatic joint). Non-finite inputs raise
ValueError: a NaN target from a singular IK must stop the arm, not be clamped into range.

`limit_step` scales the whole step uniformly rather than clipping each joint. Clipping joints
one by one changes the joint-space direction, and with it the Cartesian direction of the tool,
so a visual servo that asked for a straight move would get a bent one. A uniform scale keeps the
joint-space direction, hence (to first order, through the Jacobian) the Cartesian direction: the
tool moves less far along the path it was asked to follow.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from control.scalar_math import clip_floats

__all__ = ["LimitViolation", "clamp_to_limits", "limit_step"]


@dataclass(frozen=True)
class LimitViolation:
    """A joint target outside its limits: joint index, optional name, the value and the limit crossed."""

    joint: int
    name: str | None
    value: float
    limit: float
    side: Literal["lower", "upper"]

    def __str__(self) -> str:
        label = self.name if self.name is not None else f"joint {self.joint}"
        rel = "below lower" if self.side == "lower" else "above upper"
        return f"{label}: target {self.value:.6g} {rel} limit {self.limit:.6g}"


def _joint_vector(name: str, value: object, n: int | None = None) -> tuple[np.ndarray, list[float]]:
    """The checked joint vector, and its values as floats (a few joints cost less as floats than as arrays,
    with the same rounding: control/scalar_math.py)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D joint vector, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} joints, expected {n}")
    values: list[float] = arr.tolist()
    if not all(map(math.isfinite, values)):
        bad = np.flatnonzero(~np.isfinite(arr))
        raise ValueError(f"{name} is not finite at joint(s) {bad.tolist()}: {arr[bad].tolist()}")
    return arr, values


def clamp_to_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    names: Sequence[str] | None = None) -> tuple[np.ndarray, list[LimitViolation]]:
    """Clamp `q` into [lower, upper] joint by joint; return the clamped copy and one violation per clamped joint.

    All vectors have the same length; lower <= upper; `names` (optional) labels the joints in the
    violations. Raises ValueError on non-finite values or inconsistent shapes.
    """
    qv, qs = _joint_vector("q", q)
    n = qv.shape[0]
    lo, los = _joint_vector("lower", lower, n)
    hi, his = _joint_vector("upper", upper, n)
    if any(map(operator.gt, los, his)):
        raise ValueError(f"lower > upper at joint(s) {np.flatnonzero(lo > hi).tolist()}")
    if names is not None and len(names) != n:
        raise ValueError(f"names has {len(names)} entries, expected {n}")
    violations: list[LimitViolation] = []
    if all(map(operator.le, los, qs)) and all(map(operator.le, qs, his)) and 0.0 not in los and 0.0 not in his:
        return qv.copy(), violations  # every joint inside limits that are not zero: np.clip gives q itself
    for i, (value, a, b) in enumerate(zip(qs, los, his, strict=True)):
        if value < a:
            violations.append(LimitViolation(i, names[i] if names is not None else None, value, a, "lower"))
        elif value > b:
            violations.append(LimitViolation(i, names[i] if names is not None else None, value, b, "upper"))
    clipped = clip_floats(qs, los, his)
    return (np.clip(qv, lo, hi) if clipped is None else np.array(clipped)), violations


def limit_step(q_target: np.ndarray, q_current: np.ndarray, max_step: float | np.ndarray) -> tuple[np.ndarray, bool]:
    """Bound the change per period to `max_step` (scalar or per joint, > 0, +inf for no bound).

    When some joint would move more than its bound, the whole step q_target - q_current is scaled
    by one factor so that the most constrained joint lands exactly on its bound and the direction
    is kept (see the module docstring). Returns the new target and whether it was limited.
    """
    qt, targets = _joint_vector("q_target", q_target)
    n = qt.shape[0]
    _qc, currents = _joint_vector("q_current", q_current, n)
    if type(max_step) is float:  # the usual bound, one for every joint: what np.full(n, max_step) holds
        bounds: list[float] = [max_step] * n
    else:
        bound = np.asarray(max_step, dtype=float)
        bounds = [float(bound)] * n if bound.ndim == 0 else bound.tolist()
        if bound.ndim != 0 and bound.shape != (n,):
            raise ValueError(f"max_step must be a scalar or have {n} entries, got shape {bound.shape}")
    if not all(b > 0.0 for b in bounds):  # NaN is not > 0 either
        raise ValueError(f"max_step must be positive (or +inf), got {bounds}")
    # the array operations on floats (control/scalar_math.py): step, |step| / bound, its max, the scaled step
    step = list(map(operator.sub, targets, currents))
    ratios = list(map(operator.truediv, map(abs, step), bounds))
    ratio = max(ratios) if n else 0.0
    if math.isnan(sum(ratios)):  # np.max propagates a NaN (an infinite step over an infinite bound)
        ratio = math.nan
    if ratio <= 1.0:
        return qt.copy(), False
    return np.array([c + s / ratio for c, s in zip(currents, step, strict=True)]), True
