"""Joint-space trajectories for exercising a driver (demo, benchmarks, acceptance runs)."""

from __future__ import annotations

import numpy as np


def min_jerk(start: np.ndarray, goal: np.ndarray, duration: float, period: float) -> np.ndarray:
    """Minimum-jerk path from `start` to `goal` [rad], sampled every `period` [s].

    Returns an array of shape (ceil(duration / period), n_joints) whose last row is `goal`.
    """
    steps = max(1, int(np.ceil(duration / period - 1e-9)))
    s = np.arange(1, steps + 1) / steps
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return start + np.outer(blend, goal - start)
