"""Benchmark: per-call cost of the kinematics used each control period.

Reports medians over repeated runs (these machines are noisy), in microseconds per call:
forward kinematics and Jacobian of both arms, the Tsai closed-form IK, and DLS IK on the
RA605 from a start 0.05 rad off the solution.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from control.kinematics import (
    HIWIN_RA605,
    TSAI_5DOF,
    TSAI_GEOMETRY,
    forward,
    jacobian,
    solve_dls,
    solve_tsai,
    tool_pose,
)


def _per_call_us(fn: Callable[[int], object], count: int) -> float:
    start = time.perf_counter()
    for i in range(count):
        fn(i)
    return (time.perf_counter() - start) / count * 1e6


def run(repeats: int = 5, count: int = 2000) -> dict[str, float]:
    """Run the benchmark; returns median microseconds per call by name."""
    rng = np.random.default_rng(0)
    q5 = rng.uniform(TSAI_5DOF.lower, TSAI_5DOF.upper, size=(count, 5))
    q6 = rng.uniform(HIWIN_RA605.lower + 0.2, HIWIN_RA605.upper - 0.2, size=(count, 6))
    down = q5.copy()
    down[:, 1:4] = [0.6, -1.6, -0.5 * np.pi + 1.0]  # pitch -90 deg, elbow up
    poses = [tool_pose(TSAI_5DOF, q) for q in down]
    dls_count = max(1, count // 10)
    targets = [forward(HIWIN_RA605, q) for q in q6[:dls_count]]
    starts = q6[:dls_count] + rng.normal(scale=0.05, size=(dls_count, 6))

    cases: dict[str, tuple[Callable[[int], object], int]] = {
        "fk_5dof_us": (lambda i: forward(TSAI_5DOF, q5[i]), count),
        "jacobian_5dof_us": (lambda i: jacobian(TSAI_5DOF, q5[i]), count),
        "ik_tsai_us": (lambda i: solve_tsai(TSAI_GEOMETRY, poses[i]), count),
        "fk_ra605_us": (lambda i: forward(HIWIN_RA605, q6[i]), count),
        "jacobian_ra605_us": (lambda i: jacobian(HIWIN_RA605, q6[i]), count),
        "ik_dls_ra605_us": (lambda i: solve_dls(HIWIN_RA605, targets[i], starts[i]), dls_count),
    }
    results: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (fn, n) in cases.items():
            results[name].append(_per_call_us(fn, n))
    return {name: statistics.median(values) for name, values in results.items()}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:20s} {value:9.2f}")
