"""Benchmark: one classical IBVS period on the HIWIN RA605, IbvsLaw.step + JointVelocity.solve.

4 point features seen by the gripper camera (640x480, f = 600 px) with the tool at the bench's
ready pose (hil/configs/can_ra605.toml); each call gets other pixels and other joints, drawn
beforehand. Per-call wall times (perf_counter_ns around each call) give, per repeat, the median
and the 99th percentile in microseconds; the figures are the medians over the repeats (these
machines are noisy). `step_and_solve_*` is the pair with the "current" interaction matrix, the
period's whole share of the law; the law alone per interaction option, and the joint solve
alone, follow.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from control.kinematics import forward
from control.servo import IbvsLaw, IbvsOptions, JointVelocity
from hil.run.config import load_bench
from hil.run.config_files import builtin_config

CAMERA = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DESIRED = np.array([[270.0, 190.0], [370.0, 190.0], [370.0, 290.0], [270.0, 290.0]])
DEPTH = 0.3


def tool_from_camera() -> np.ndarray:
    """The gripper camera 5 cm ahead of the flange on the tool axis, image x along -y_tool."""
    t = np.eye(4)
    t[:3, :3] = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    t[2, 3] = 0.05
    return t


def _percentiles(fn: Callable[[int], object], count: int) -> tuple[float, float]:
    """Median and 99th percentile [us] of `count` timed calls fn(0) ... fn(count - 1)."""
    times = np.empty(count)
    clock = time.perf_counter_ns
    for i in range(count):
        start = clock()
        fn(i)
        times[i] = clock() - start
    return float(np.median(times)) * 1e-3, float(np.percentile(times, 99)) * 1e-3


def run(count: int = 20000, repeats: int = 5) -> dict[str, float]:
    """Median and p99 microseconds per call (medians over repeats) by name."""
    bench = load_bench(builtin_config("can_ra605.toml"))
    arm = bench.arm.dh
    ready = bench.arm.solve(bench.arm.ready, np.zeros(arm.n)).q
    assert ready is not None
    rng = np.random.default_rng(0)
    pixels = DESIRED + np.array([25.0, -15.0]) + rng.normal(scale=5.0, size=(count, 4, 2))
    depths = DEPTH + rng.normal(scale=0.01, size=(count, 4))
    joints = ready + rng.normal(scale=0.02, size=(count, arm.n))
    assert forward(arm, ready)[2, 2] < -0.999  # the tool points down
    solver = JointVelocity(arm, tool_from_camera())
    laws = {mode: IbvsLaw(IbvsOptions(gain=0.8, interaction=mode), CAMERA, DESIRED, DEPTH)
            for mode in ("current", "desired", "mean")}
    current = laws["current"]
    twists = [current.step(p, d).twist for p, d in zip(pixels, depths, strict=True)]

    cases: dict[str, Callable[[int], object]] = {
        "step_and_solve": lambda i: solver.solve(joints[i], current.step(pixels[i], depths[i]).twist),
        **{f"law_{mode}": (lambda i, law=law: law.step(pixels[i], depths[i])) for mode, law in laws.items()},
        "joint_solve": lambda i: solver.solve(joints[i], twists[i]),
    }
    results: dict[str, list[tuple[float, float]]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            results[name].append(_percentiles(fn, count))
    figures: dict[str, float] = {}
    for name, values in results.items():
        figures[f"{name}_median_us"] = statistics.median(v[0] for v in values)
        figures[f"{name}_p99_us"] = statistics.median(v[1] for v in values)
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:28s} {value:9.2f}")
