"""Joint-space trajectories (the approach to the ready pose, the demo, benchmarks) and the ready pose."""

from __future__ import annotations

import numpy as np

from control.kinematics import ToolPose


def min_jerk(start: np.ndarray, goal: np.ndarray, duration: float, period: float) -> np.ndarray:
    """Minimum-jerk path from `start` to `goal` [rad], sampled every `period` [s].

    Returns an array of shape (ceil(duration / period), n_joints) whose last row is `goal`.
    """
    steps = max(1, int(np.ceil(duration / period - 1e-9)))
    s = np.arange(1, steps + 1) / steps
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return start + np.outer(blend, goal - start)


READY_POSE = ToolPose(x=0.30, y=0.0, z=0.30, yaw=0.0)
"""Where every run starts: tool down above the table, 0.30 m out, at the travel height."""
