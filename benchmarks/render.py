"""Benchmark: cost of one synthetic camera frame of the default work cell (640x480 BGR).

Reports medians over repeated runs, in milliseconds per frame and frames per second: the fixed
overhead camera (static layer cached), the gripper camera moving along a short path over the
table (everything re-rendered each frame), and the overhead camera with noise, blur and lighting.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from control.kinematics import TSAI_GEOMETRY, ToolPose, forward, solve_tsai, tsai_arm
from sim_backends.pinhole import GripperCameraMount, PinholeCamera
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import RenderParams, overhead_camera_pose, render


def _per_frame_ms(fn: Callable[[int], object], count: int) -> float:
    start = time.perf_counter()
    for i in range(count):
        fn(i)
    return (time.perf_counter() - start) / count * 1e3


def run(repeats: int = 5, count: int = 200) -> dict[str, float]:
    """Run the benchmark; returns median ms per frame and fps by camera."""
    cell, camera = default_workcell(), PinholeCamera()
    overhead = overhead_camera_pose()
    arm = tsai_arm(TSAI_GEOMETRY)
    mount = GripperCameraMount.for_reference_pixel(camera, 320.0, 0.05, 0.30)
    poses = []
    for i in range(count):
        s = i / max(count - 1, 1)
        ik = solve_tsai(TSAI_GEOMETRY, ToolPose(0.12 + 0.06 * s, -0.2 + 0.4 * s, 0.30, 0.3 * s))
        assert ik.q is not None
        poses.append(mount.camera_pose(forward(arm, ik.q)))
    rng = np.random.default_rng(0)
    effects = RenderParams(noise_sigma=2.0, blur_ksize=3, gain=1.05, offset=-4.0)
    cases: dict[str, Callable[[int], object]] = {
        "overhead": lambda i: render(cell, overhead, camera),
        "gripper": lambda i: render(cell, poses[i], camera),
        "overhead_effects": lambda i: render(cell, overhead, camera, params=effects, rng=rng),
    }
    out: dict[str, float] = {}
    for name, fn in cases.items():
        fn(0)
        ms = statistics.median(_per_frame_ms(fn, count) for _ in range(repeats))
        out[f"{name}_ms"] = ms
        out[f"{name}_fps"] = 1e3 / ms
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:24s} {value:9.2f}")
