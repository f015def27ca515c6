"""Benchmark: recording a run to MCAP: two 640x480 cameras at 30 fps, joints and internals at 50 Hz.

The loop runs unpaced (as in lockstep, faster than real time) with a queue deep enough to hold
the run, so the writer thread works concurrently with the loop. Reports the median over repeats
of: throughput (messages/s and MB/s of file, from the first call to the end of `close`), how
many times real time the recorder sustained, and the control-thread cost per period (median
and 99th percentile microseconds spent in the recorder calls of one period).
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from recordings import ARM_FRAMES, CONTROLLER_GROUPS, Recorder
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import RenderParams, overhead_camera_pose, render

RATE, FPS = 50, 30
JOINTS = [f"joint{i}" for i in range(1, 6)]
GROUPS = {name: list(names) for name, names in CONTROLLER_GROUPS.items() if names is not None}


def _frames(count: int, seed: int) -> list[np.ndarray]:
    """Rendered frames of the default work cell from the overhead camera, with sensor noise and blur."""
    cell, camera = default_workcell(), PinholeCamera()
    rng = np.random.default_rng(seed)
    effects = RenderParams(noise_sigma=2.0, blur_ksize=3, gain=1.05, offset=-4.0)
    return [render(cell, overhead_camera_pose(), camera, params=effects, rng=rng) for _ in range(count)]


def _one_run(path: Path, seconds: float, frames: list[np.ndarray]) -> dict[str, float]:
    periods = int(seconds * RATE)
    q = np.zeros(len(JOINTS))
    per_period: list[float] = []
    messages = 0
    start = time.perf_counter()
    rec = Recorder(path, run_info={"bench": "benchmark", "clock": "lockstep"}, queue_size=1 << 16)
    for p in range(periods):
        t = p / RATE
        q = q + 0.001
        links = [(ARM_FRAMES[i], ARM_FRAMES[i + 1], np.eye(4)) for i in range(6)]
        values = {g: np.full(len(n), 0.1 * p) for g, n in GROUPS.items()}
        camera = p == 0 or (p * FPS) // RATE != ((p - 1) * FPS) // RATE
        t0 = time.perf_counter()
        rec.joint_state("commanded", p, t, JOINTS, q, q)
        rec.joint_state("measured", p, t, JOINTS, q, q)
        rec.joint_state("target", p, t, JOINTS, q)
        for group, names in GROUPS.items():
            rec.internals(group, p, t, names, values[group])
        rec.internals("ibvs_singular_values", p, t, None, values["world_error"])
        rec.transforms(p, t, links)
        if camera:
            rec.image("overhead", p, t, frames[p % len(frames)])
            rec.image("gripper", p, t, frames[(p + 1) % len(frames)])
        per_period.append(time.perf_counter() - t0)
        messages += 10 + (2 if camera else 0)
    rec.close()
    elapsed = time.perf_counter() - start
    lost = sum(rec.lost.values())
    size_mb = path.stat().st_size / 1e6
    per_period.sort()
    return {
        "messages_per_s": messages / elapsed,
        "mb_per_s": size_mb / elapsed,
        "realtime_factor": seconds / elapsed,
        "control_us_per_period": statistics.median(per_period) * 1e6,
        "control_us_per_period_p99": per_period[min(len(per_period) - 1, math.ceil(0.99 * len(per_period)))] * 1e6,
        "file_mb": size_mb,
        "lost": float(lost),
    }


def run(repeats: int = 3, seconds: float = 5.0) -> dict[str, float]:
    """Run the benchmark; returns medians over `repeats` runs of `seconds` simulated seconds each."""
    frames = _frames(8, seed=0)
    results = []
    with tempfile.TemporaryDirectory(prefix="hil-bench-recording-") as tmp:
        for i in range(repeats):
            results.append(_one_run(Path(tmp) / f"run{i}.mcap", seconds, frames))
    return {key: statistics.median(r[key] for r in results) for key in results[0]}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:28s} {value:12.2f}")
