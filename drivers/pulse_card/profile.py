"""The host's per-period step plan for an axis it drives to a target itself (the gripper).

The joints get a new target every period from the controller; the gripper gets one target
(open or closed) and the driver moves it there over several periods. The plan uses the card's
own integer rules (docs/pulse_card_protocol.md section 5) on the axis's AXIS_CONFIG, so the
card never has to cut a segment: it stays under max_rate and under the acceleration allowance,
brakes in time to stop at the target, and never asks for a rate under the start rate (such a
segment would be truncated to nothing), folding a short last step into the one before.
"""

from __future__ import annotations

import math

from drivers.pulse_card.wire import AxisConfig

_US_PER_S = 1_000_000


def steps_toward(remaining: int, last_rate: int, axis: AxisConfig, period_us: int) -> int:
    """Signed steps to emit in the next `period_us` toward a target `remaining` steps away.

    `last_rate` is the signed rate [steps/s] of the axis's previous segment (0 from rest). Returns
    0 when the target is reached, or when it is closer than one start-rate segment (a move that
    short would be truncated by the card).
    """
    if remaining == 0 or period_us <= 0:
        return 0
    sign = 1 if remaining > 0 else -1
    distance = abs(remaining)
    t = period_us
    n_min = max(1, -(-axis.min_rate * t // _US_PER_S))  # smallest count the card does not truncate
    if distance < n_min:
        return 0
    n_rate = axis.max_rate * t // _US_PER_S
    r_prev = abs(last_rate) if last_rate == 0 or (last_rate > 0) == (sign > 0) else 0
    n_accel = (max(r_prev, axis.min_rate) + axis.max_accel * t // _US_PER_S) * t // _US_PER_S
    n_limit = min(n_rate, n_accel)
    n = min(distance, n_limit, max(n_min, _braking_count(distance, axis, t)))
    rest = distance - n
    if 0 < rest < n_min:  # the last step would be truncated: leave one start-rate step, or take it now
        n = distance - n_min if distance >= 2 * n_min else min(distance, n_limit)
    return sign * n if n >= n_min else 0


def _braking_count(distance: int, axis: AxisConfig, period_us: int) -> int:
    """Largest count this period after which the axis can still brake to its start rate before the target.

    With v = n / T the rate this period and a the acceleration limit: (v^2 - v_min^2) / (2 a) <= distance - n.
    """
    a = float(axis.max_accel)
    t = period_us / _US_PER_S
    v_min = float(axis.min_rate)
    at2 = a * t * t
    n = at2 * (math.sqrt(1.0 + 2.0 * (distance + v_min * v_min / (2.0 * a)) / at2) - 1.0)
    return max(0, math.floor(n))
