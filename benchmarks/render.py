"""Benchmark: cost of one synthetic camera frame of the default work cell (640x480 BGR).

Reports medians over repeated runs, in milliseconds per frame and frames per second. Without a
cache of its own (`render`'s shared one, as callers that pass none): the fixed overhead camera, the
gripper camera moving along a short path over the table, and the overhead camera with noise, blur
and lighting. With a `RenderCache` per camera (as the bench's synthetic cameras keep): the overhead
camera with nothing moving (`overhead_cached`), with one object carried over the table
(`overhead_moving`), with every object moving every frame (`overhead_all_moving`), with effects
(`overhead_effects_cached`); the gripper camera moving (`gripper_moving`) and standing still while an
object moves below it (`gripper_still`). Each run of a cached case starts from a fresh cache.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from control.kinematics import TSAI_GEOMETRY, ToolPose, forward, solve_tsai, tsai_arm
from sim_backends.pinhole import GripperCameraMount, PinholeCamera
from sim_backends.workcell import WorkCell, default_workcell
from sim_backends.workcell.render import RenderCache, RenderParams, overhead_camera_pose, render

Frame = Callable[[int], object]


def _per_frame_ms(make: Callable[[], Frame], count: int) -> float:
    """ms per frame of frames 0..count-1 of a fresh `make()`, after two warm-up frames -1 (a pose's
    static layer is kept from its second frame on)."""
    fn = make()
    fn(-1)
    fn(-1)
    start = time.perf_counter()
    for i in range(count):
        fn(i)
    return (time.perf_counter() - start) / count * 1e3


def _gripper_poses(camera: PinholeCamera, count: int) -> list[np.ndarray]:
    arm = tsai_arm(TSAI_GEOMETRY)
    mount = GripperCameraMount.for_reference_pixel(camera, 320.0, 0.05, 0.30)
    poses = []
    for i in range(count):
        s = i / max(count - 1, 1)
        ik = solve_tsai(TSAI_GEOMETRY, ToolPose(0.12 + 0.06 * s, -0.2 + 0.4 * s, 0.30, 0.3 * s))
        assert ik.q is not None
        poses.append(mount.camera_pose(forward(arm, ik.q)))
    return poses


def _carried(cell: WorkCell, count: int) -> list[WorkCell]:
    """The cell with its third object lifted and carried across the table, one step a frame."""
    cells = []
    for i in range(count):
        s = i / max(count - 1, 1)
        objects = list(cell.objects)
        objects[2] = replace(objects[2], position=(0.12 + 0.15 * s, 0.2 - 0.3 * s, 0.05 + 0.2 * math.sin(math.pi * s)),
                             yaw=0.5 * s)
        cells.append(replace(cell, objects=tuple(objects)))
    return cells


def _all_moving(cell: WorkCell, count: int) -> list[WorkCell]:
    """The cell with every object shifted and turned a little differently every frame."""
    return [replace(cell, objects=tuple(
        replace(o, position=(o.position[0] + 0.01 * math.sin(i / 7 + k), o.position[1] + 0.01 * math.cos(i / 5 + k),
                             0.0), yaw=o.yaw + 0.01 * i) for k, o in enumerate(cell.objects))) for i in range(count)]


def run(repeats: int = 5, count: int = 200) -> dict[str, float]:
    """Run the benchmark; returns median ms per frame and fps by case."""
    cell, camera = default_workcell(), PinholeCamera()
    overhead = overhead_camera_pose()
    poses = _gripper_poses(camera, count)
    carried, moving = _carried(cell, count), _all_moving(cell, count)
    rng = np.random.default_rng(0)
    effects = RenderParams(noise_sigma=2.0, blur_ksize=3, gain=1.05, offset=-4.0)

    def cached(frame: Callable[[int, RenderCache], object]) -> Callable[[], Frame]:
        def make() -> Frame:
            cache = RenderCache()
            return lambda i: frame(i, cache)
        return make

    grip = [*poses, overhead]  # frame -1 (warm-up) of a moving gripper: a pose off its path
    held, shifted = [*carried, cell], [*moving, cell]  # frame -1: the cell as it starts
    cases: dict[str, Callable[[], Frame]] = {
        "overhead": lambda: lambda i: render(cell, overhead, camera),
        "gripper": lambda: lambda i: render(cell, grip[i], camera),
        "overhead_effects": lambda: lambda i: render(cell, overhead, camera, params=effects, rng=rng),
        "overhead_cached": cached(lambda i, c: render(cell, overhead, camera, cache=c)),
        "overhead_moving": cached(lambda i, c: render(held[i], overhead, camera, cache=c)),
        "overhead_all_moving": cached(lambda i, c: render(shifted[i], overhead, camera, cache=c)),
        "overhead_effects_cached": cached(lambda i, c: render(cell, overhead, camera, params=effects, rng=rng,
                                                              cache=c)),
        "gripper_moving": cached(lambda i, c: render(cell, grip[i], camera, cache=c)),
        "gripper_still": cached(lambda i, c: render(held[i], poses[0], camera, cache=c)),
    }
    out: dict[str, float] = {}
    for name, make in cases.items():
        ms = statistics.median(_per_frame_ms(make, count) for _ in range(repeats))
        out[f"{name}_ms"] = ms
        out[f"{name}_fps"] = 1e3 / ms
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:28s} {value:9.2f}")
