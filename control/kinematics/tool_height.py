"""The tool point's height above the base by the D-H recursion on floats, for a bound check.

`Supervisor.joints` only asks whether the tool point is below the table plane: one number of the
whole forward transform. Worked out from the tool back to the base on Python floats (each link:
p <- Rz(theta) (Rx(alpha) p) + [a cos theta, a sin theta, d]) it costs a fraction of `forward`'s
array products, but it rounds differently: it is within `HEIGHT_ERROR_BOUND` of `forward`'s z, so a
check that compares it to a threshold takes `forward`'s exact z whenever the two could disagree.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

from control.kinematics.dh import DHArm

HEIGHT_ERROR_BOUND = 1e-9
"""How far [m] `tool_height` may be from `forward(arm, q)[2, 3]`, with a wide margin: both are sums of
a few dozen products of numbers below a few metres, each rounded to float64 (errors of order 1e-15 m)."""


def tool_height(arm: DHArm, q: Sequence[float]) -> float:
    """z [m] of the tool point in the base frame at joint angles `q` (floats, one per link), to within
    `HEIGHT_ERROR_BOUND` of `forward(arm, q)[2, 3]`."""
    (x, y, z), links = _constants(arm)
    if len(q) != len(links):
        raise ValueError(f"arm {arm.name!r} has {len(links)} joints; q has {len(q)}")
    for (a, ca, sa, d, offset), angle in zip(links, reversed(q), strict=True):
        y, z = ca * y - sa * z, sa * y + ca * z  # Rx(alpha)
        c, s = math.cos(angle + offset), math.sin(angle + offset)
        x, y = c * x - s * y + a * c, s * x + c * y + a * s  # Rz(theta), then the link's a
        z += d
    return z


@functools.lru_cache(maxsize=8)
def _constants(arm: DHArm) -> tuple[tuple[float, float, float], tuple[tuple[float, ...], ...]]:
    """The tool point in the last D-H frame, and (a, cos alpha, sin alpha, d, theta offset) per link,
    tool end first (an arm is immutable and hashed by identity)."""
    tool = tuple(float(v) for v in arm.tool[:3, 3])
    links = tuple((link.a, math.cos(link.alpha), math.sin(link.alpha), link.d, link.theta_offset)
                  for link in reversed(arm.links))
    return (tool[0], tool[1], tool[2]), links
