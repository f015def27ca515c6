"""Benchmark: recording a run to MCAP, as the bench loop records it, at 50 Hz.

Each period makes the loop's own recorder calls through `hil.run.telemetry.Telemetry` (what
`hil.run.loop` calls, in its order): the gripper frame's age when the controller used one
(`gripper_frame`, every `RECORD_EVERY` periods as in the loop's vision periods), the reactive
controller's internals (task, world or image error, reactive velocity), then `period`: joints
commanded, target and measured (with velocities), the gripper group, three /tf frames, the
gripper camera's 640x480 image every `RECORD_EVERY` = 3 periods and the overhead one's every
30th; an event now and then. Frames are rendered work-cell views (JPEG sizes like a real run's).

The loop runs unpaced (as in lockstep, faster than real time) with a queue deep enough to hold
the run, so the writer thread works concurrently with the loop. Reports the median over repeats
of: throughput (messages/s and MB/s of file, from the first call to the end of `close`), how
many times real time the recorder sustained, and the control-thread cost per period (median
and 99th percentile microseconds spent in the telemetry calls of one period).
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from control.controllers import Internal
from drivers import JointState
from drivers.cameras import Frame
from hil.run.clocks import LockstepClock
from hil.run.telemetry import Telemetry
from recordings import Recorder
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import overhead_camera_pose, render

RATE = 50
RECORD_EVERY = 3  # the bench file's cameras.record_every default
JOINTS = tuple(f"joint{i}" for i in range(1, 6))
_TASK = ("state", "stationary_count", "periods_in_state", "object_seen", "error")
_WORLD_ERROR, _IMAGE_ERROR = ("e_x", "e_y", "e_z", "norm"), ("e_u", "e_v", "norm")
_VELOCITY = ("vx", "vy", "vz", "omega")


def camera_frames(count: int) -> dict[str, list[np.ndarray]]:
    """Rendered 640x480 frames of the default work cell: overhead (1 m up) and gripper (0.35 m above a spot)."""
    cell, camera = default_workcell(), PinholeCamera()
    spots = [(0.22 + 0.02 * k, -0.1 + 0.03 * k) for k in range(count)]
    return {"overhead": [render(cell, overhead_camera_pose(), camera) for _ in range(min(count, 2))],
            "gripper": [render(cell, overhead_camera_pose(height=0.35, above=spot), camera) for spot in spots]}


class _Camera:
    """A camera handing out prepared frames in turn (the loop's `Camera.read`)."""

    def __init__(self, name: str, images: list[np.ndarray]) -> None:
        self.name, self.images, self.index = name, images, 0

    def read(self) -> Frame:
        frame = Frame(self.images[self.index % len(self.images)], 0.0, self.index, self.name)
        self.index += 1
        return frame


def _pose(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = (x, y, z)
    return pose


def loop_recording(recorder: Recorder, periods: int, frames: dict[str, list[np.ndarray]]) -> Iterator[float]:
    """Record `periods` periods as the bench loop does; yields each period's seconds spent in the telemetry calls."""
    clock = LockstepClock(1.0 / RATE)
    telemetry = Telemetry(recorder, clock, JOINTS, RECORD_EVERY)
    cameras = {name: _Camera(name, images) for name, images in frames.items()}
    overhead = overhead_camera_pose()
    for p in range(periods):
        s = p / max(periods - 1, 1)
        q_target = np.array([0.4 * math.sin(math.pi * s + j) for j in range(len(JOINTS))])
        q_cmd = 0.9 * q_target
        state = JointState(stamp=clock.now(), host_time=clock.now(), positions=np.round(q_cmd, 3),
                           velocities=np.full(len(JOINTS), 0.01 * s), gripper=min(1.0, 2.0 * s))
        tool = _pose(0.25 + 0.1 * s, 0.05 * s, 0.3 - 0.1 * s)
        tf = [("world", "tool", tool), ("world", "camera_gripper", tool @ _pose(0.0, 0.0, 0.03)),
              ("world", "camera_overhead", overhead)]
        vision = p % RECORD_EVERY == 0
        group, names = ("image_error", _IMAGE_ERROR) if vision else ("world_error", _WORLD_ERROR)
        internals = [Internal("task", _TASK, (3.0, float(p % 7), float(p % 50), float(vision), 0.01 * s)),
                     Internal(group, names, tuple(0.01 * (1 - s) * (k + 1) for k in range(len(names)))),
                     Internal("reactive_velocity", _VELOCITY, (0.01 * (1 - s), -0.005, 0.0, 0.02 * s))]
        images = [(name, cameras[name].read().image) for name in telemetry.images_due()]  # rendered before
        t0 = time.perf_counter()
        for name, image in images:  # the loop records the period's images first (the scene vision saw)
            telemetry.image(name, image)
        if p % (10 * RATE) == 0:
            telemetry.log("INFO", "task", f"state change at period {p}")
        if vision:
            telemetry.gripper_frame(0.02, 1.5 * s)
        telemetry.internals(internals)
        telemetry.period(q_target, q_cmd, state, 1.0 if s > 0.5 else 0.0, tf)
        yield time.perf_counter() - t0
        clock.tick()


def _one_run(path: Path, seconds: float, frames: dict[str, list[np.ndarray]]) -> dict[str, float]:
    periods = int(seconds * RATE)
    start = time.perf_counter()
    rec = Recorder(path, run_info={"bench": "benchmark", "clock": "lockstep"}, queue_size=1 << 16)
    per_period = sorted(loop_recording(rec, periods, frames))
    summary = rec.close()
    elapsed = time.perf_counter() - start
    size_mb = path.stat().st_size / 1e6
    return {
        "messages_per_s": int(summary["messages_total"]) / elapsed,
        "mb_per_s": size_mb / elapsed,
        "realtime_factor": seconds / elapsed,
        "control_us_per_period": statistics.median(per_period) * 1e6,
        "control_us_per_period_p99": per_period[min(len(per_period) - 1, math.ceil(0.99 * len(per_period)))] * 1e6,
        "file_mb": size_mb,
        "lost": float(sum(rec.lost.values())),
    }


def run(repeats: int = 3, seconds: float = 5.0) -> dict[str, float]:
    """Run the benchmark; returns medians over `repeats` runs of `seconds` simulated seconds each."""
    frames = camera_frames(8)
    results = []
    with tempfile.TemporaryDirectory(prefix="hil-bench-recording-") as tmp:
        for i in range(repeats):
            results.append(_one_run(Path(tmp) / f"run{i}.mcap", seconds, frames))
    return {key: statistics.median(r[key] for r in results) for key in results[0]}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:28s} {value:12.2f}")
