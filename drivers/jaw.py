"""A gripper's jaw travel in its drive's units: closure 0.0 (fully open) .. 1.0 (fully closed).

Every driver's gripper is a motor whose position at the open and at the closed end is known in its
own units (steps, servo counts, encoder increments); closure maps linearly between them.
"""

from __future__ import annotations


def jaw_position(open_end: int, closed_end: int, closure: float) -> int:
    """The drive position of a closure in [0, 1] (round half to even)."""
    return round(open_end + closure * (closed_end - open_end))


def jaw_closure(open_end: int, closed_end: int, position: int, clip: bool = True) -> float:
    """The closure of a drive position: 0.0 at the open end, 1.0 at the closed end (clipped to [0, 1])."""
    value = (position - open_end) / (closed_end - open_end)
    return min(max(value, 0.0), 1.0) if clip else value
