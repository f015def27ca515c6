"""Time per servo step of several controllers on the same inputs: a recorded servo run, replayed.

A servo run records, per start, its desired image (`/controller/servo_goal`) and, per servo
period, the feature error and the measured joints. `recorded_episodes` rebuilds from them the
exact `ServoTask` and `ControllerInput` sequence the run's controller saw; `time_steps` feeds
that sequence to any servo controller and times each `step` alone (`time.perf_counter`), in
this process with nothing else running: so the IBVS, FCMAC-T-S and CMAC figures of Fig. 14 come
from identical inputs, and no emulator thread competes for the interpreter while they are timed.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.controllers import Controller, ControllerInput, ControllerSetup, controller_class
from control.servo_task import ServoTask
from hil.run.cameras import gripper_mount
from hil.run.config import BenchConfig
from recordings import read_recording


@dataclass(frozen=True)
class Episode:
    """One start of a recorded servo run: its task and the inputs of its servo periods."""

    task: ServoTask
    inputs: tuple[ControllerInput, ...]


def _names(message: Any) -> tuple[str, ...]:
    return tuple(str(message.layout.dim[0].label).split(","))


def recorded_episodes(path: Path, period_s: float, plane_z: float = 0.0, tolerance_px: float = 1.0) -> list[Episode]:
    """The servo episodes of a recording (see the module docstring)."""
    rec = read_recording(path)
    goals = rec.messages.get("/controller/servo_goal", [])
    if not goals or "/controller/feature_error" not in rec.messages:
        raise ValueError(f"{path}: no servo episodes (/controller/servo_goal and /controller/feature_error); record "
                         "a servo run: `hil run hil/configs/pan_servo.toml --bench hil/configs/can_ra605.toml`")
    errors = {m.sequence: np.asarray(m.message.data, dtype=float) for m in rec.messages["/controller/feature_error"]}
    stepped = {m.sequence for m in rec.messages["/controller/joint_step"]}
    joints = {m.sequence: m.message for m in rec.messages["/joints/measured"]}
    out = []
    for i, goal in enumerate(goals):
        names = _names(goal.message)
        n = sum(1 for name in names if name.startswith("z_"))
        labels = tuple(name[2:] for name in names if name.startswith("z_"))
        data = np.asarray(goal.message.data, dtype=float)
        desired, depth = data[:2 * n].reshape(n, 2), data[2 * n:]
        task = ServoTask(f"episode {i + 1}", labels, desired, depth, plane_z, tolerance_px)
        end = goals[i + 1].sequence if i + 1 < len(goals) else max(errors, default=0) + 1
        inputs = []
        for period in sorted(p for p in stepped if goal.sequence <= p < end):
            js = joints.get(period - 1, joints.get(period))  # the state the controller stepped from
            if js is None or period not in errors:
                continue
            q = np.asarray(js.position, dtype=float)
            features = desired + errors[period][:2 * n].reshape(n, 2)
            inputs.append(ControllerInput(period, period * period_s, period_s, q, np.asarray(js.velocity, dtype=float),
                                          q, None, features=features))
        out.append(Episode(task, tuple(inputs)))
    return out


def servo_setup(bench: BenchConfig, controller: type[Controller], options: dict[str, Any]) -> ControllerSetup:
    """The setup a servo run on `bench` gives `controller` (its camera and hand-eye transform as the
    servo job mounts it), with the [controller] `options` checked."""
    mount = gripper_mount(bench, controller.travel_height)
    return ControllerSetup(arm=bench.arm.dh, period_s=bench.period_s, joint_names=bench.arm.dh.joint_names,
                           slowest_joint_speed=0.0, lever_arm=bench.arm.lever_arm,
                           reference_pixel=bench.reference_pixel, options=controller.parse_options(options),
                           camera_matrix=bench.gripper.matrix, tool_from_camera=mount.camera_pose(np.eye(4)))


def time_steps(bench: BenchConfig, name: str, options: dict[str, Any], episodes: list[Episode],
               repeats: int = 3) -> np.ndarray:
    """Seconds per `step` of controller `name` over every input of `episodes`, `repeats` times (the
    garbage collector off while timing, as a real-time loop would run)."""
    cls = controller_class(name)
    controller = cls(servo_setup(bench, cls, options))
    times = []
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for episode in episodes:
                controller.begin(episode.task)
                for inp in episode.inputs:
                    t0 = time.perf_counter()
                    controller.step(inp)
                    times.append(time.perf_counter() - t0)
    finally:
        if enabled:
            gc.enable()
    return np.array(times)
