"""Benchmark: cost of one controller step, and of one closed-loop period on the emulated bench.

`ibvs_step_us` is the reactive law (eqs. 8-10) + closed-form IK + joint step limit, the
controller's whole share of a period; `task_step_us` is the same through the pick-and-place
state machine. `closed_loop_period_us` adds the camera model, the pulse-card driver's MOVE
round trip through the pty and the emulated card; `closed_loop_vs_realtime` is how many
times faster than real time (Ts = 20 ms) the emulated bench runs. Medians over repeats.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from control.joint_safety import limit_step
from control.kinematics import TSAI_GEOMETRY, ToolPose, solve_tsai
from control.reactive_laws import CUBE_PERIOD, ibvs_step
from control.task import PickPlaceStateMachine, PickPlaceTask, TaskObservation, table_v_functions
from hil.emulated.point_bench import point_bench, servo_to_point
from hil.run.trajectory import READY_POSE
from sim_backends.point_world import PointObject, PointWorld

TS = 0.02


def _controller_step_us(count: int) -> float:
    f1, _f2, f3 = table_v_functions("hardware_aware")
    x_ref = np.array([320.0, 320.0])
    q = solve_tsai(TSAI_GEOMETRY, READY_POSE).q
    assert q is not None
    rng = np.random.default_rng(0)
    pixels = x_ref + rng.normal(scale=30.0, size=(count, 2))
    start = time.perf_counter()
    for pixel in pixels:
        step = ibvs_step(x_ref, pixel, 0.1, 0.0, READY_POSE.position, READY_POSE.yaw, f1, f3, TS, period=CUBE_PERIOD)
        d = step.desired
        ik = solve_tsai(TSAI_GEOMETRY, ToolPose(d.x, d.y, d.z, d.yaw), q_current=q)
        limit_step(ik.q, q, 0.05)
    return (time.perf_counter() - start) / count * 1e6


def _task_step_us(count: int) -> float:
    machine = PickPlaceStateMachine(PickPlaceTask("cube", (0.33, 0.04), (0.2, -0.2), hole_theta=math.radians(20)))
    q = solve_tsai(TSAI_GEOMETRY, READY_POSE).q
    obs = TaskObservation(x_e=READY_POSE.position, theta_e=0.0, stationary=False, object_pixel=np.array([330.0, 300.0]),
                          object_angle=0.1, gripper_closed=False, gripper_open=True)
    start = time.perf_counter()
    for _ in range(count):
        d = machine.step(obs, TS).pose
        solve_tsai(TSAI_GEOMETRY, ToolPose(d.x, d.y, d.z, d.yaw), q_current=q)
    return (time.perf_counter() - start) / count * 1e6


def _closed_loop_period_us(periods: int) -> float:
    obj = PointObject("cube", "cube", np.array([0.33, 0.04, 0.0]), yaw=0.3)
    f1, _f2, f3 = table_v_functions("hardware_aware")
    with point_bench(PointWorld([obj], [])) as bench:
        bench.move_to(READY_POSE)
        start = time.perf_counter()
        servo_to_point(bench, obj, f1, f3, periods)
        return (time.perf_counter() - start) / periods * 1e6


def run(repeats: int = 5, count: int = 2000, periods: int = 300) -> dict[str, float]:
    """Run the benchmark; medians in microseconds, and the emulated bench's speed-up."""
    ibvs = statistics.median(_controller_step_us(count) for _ in range(repeats))
    task = statistics.median(_task_step_us(count) for _ in range(repeats))
    loop = statistics.median(_closed_loop_period_us(periods) for _ in range(repeats))
    return {
        "ibvs_step_us": ibvs,
        "task_step_us": task,
        "closed_loop_period_us": loop,
        "closed_loop_vs_realtime": TS * 1e6 / loop,
    }
