"""Benchmark: replay conversion speed, MCAP session -> Rerun .rrd, as a multiple of real time.

The session is recorded once as the bench loop records a run (`benchmarks.recording.loop_recording`:
the loop's own Telemetry calls at 50 Hz: three joint states, the gripper group and the reactive
controller's internals every period, three /tf frames, the gripper camera's 640x480 frame every
3rd period and the overhead one's every 30th, events), with a run's table and objects in the
metadata. Each repeat reads it back (`load_recording`) and replays it into a .rrd file, after one
untimed replay (first-use costs in Rerun and numpy are the process's, like its imports, not the
conversion's). The figure is session duration / conversion wall time (median), with and without
the read.

`write_synthetic_session` writes another session, with every replay feature in it (the arm's
link chain, an overhead detection group), for the replay tests.
"""

from __future__ import annotations

import itertools
import math
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from recordings.recorder import Recorder

JOINTS = ("j1", "j2", "j3", "j4", "j5")
ARM = ("base", "link1", "link2", "link3", "link4", "link5", "tool")


def _frame(width: int, height: int, u: float, v: float) -> np.ndarray:
    img = np.full((height, width, 3), 90, np.uint8)
    cv2.circle(img, (int(u), int(v)), max(width // 20, 3), (0, 0, 220), -1)
    return img


def _rz(angle: float, x: float, z: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, x], [s, c, 0, 0], [0, 0, 1, z], [0, 0, 0, 1]], float)


def write_synthetic_session(path: Path, seconds: float = 5.0, rate_hz: float = 50.0, *,
                            width: int = 320, height: int = 240) -> int:
    """Record a synthetic session with the project's Recorder (lockstep clock); returns the message count.

    Two cameras and joint states (target, commanded, measured) at the loop rate, image error,
    reactive velocity and an overhead detection box (u, v, w, h), /tf of the arm and both cameras,
    a few events; run metadata with the table and two objects.
    """
    periods = round(seconds * rate_hz)
    ts = 1.0 / rate_hz
    frames = [_frame(width, height, width * (0.2 + 0.6 * k / 15), height * 0.5) for k in range(16)]
    run_info = {"clock": "lockstep", "seed": 0, "rate_hz": rate_hz, "driver": "synthetic",
                "table": {"centre": [0.25, 0.0], "size": [0.8, 1.0]},
                "objects": [{"name": "red cube", "position": [0.30, 0.10, 0.0]},
                            {"name": "blue sphere", "position": [0.28, -0.12, 0.0]}],
                "targets": [{"name": "square hole", "position": [0.20, 0.25, 0.0]}]}
    attachments = {"bench.toml": "[driver]\nkind = 'synthetic'\n", "scenario.toml": "[task]\nobjects = 2\n"}
    with Recorder(path, run_info=run_info, attachments=attachments, queue_size=16 * periods + 64) as rec:
        for k in range(periods):
            t = k * ts
            s = k / max(periods - 1, 1)
            if k == 0:
                rec.log(k, t, "INFO", "task", "run started")
            if k == periods // 2:
                rec.log(k, t, "WARNING", "supervisor", "switch to fine alignment")
            for cam in ("overhead", "gripper"):
                rec.image(cam, k, t, frames[k % len(frames)])
            target = [0.4 * math.sin(math.pi * s + j) for j in range(len(JOINTS))]
            cmd = [0.9 * a for a in target]
            meas = [round(c / 0.001) * 0.001 for c in cmd]
            vel = [0.1 * j for j in range(len(JOINTS))]
            rec.joint_state("target", k, t, JOINTS, target, vel)
            rec.joint_state("commanded", k, t, JOINTS, cmd, vel)
            rec.joint_state("measured", k, t, JOINTS, meas, vel)
            eu, ev = 100.0 * (1 - s), -50.0 * (1 - s)
            rec.internals("image_error", k, t, ("e_u", "e_v", "norm"), (eu, ev, math.hypot(eu, ev)))
            rec.internals("reactive_velocity", k, t, ("vx", "vy", "vz", "omega"),
                          (0.01 * (1 - s), -0.005, 0.0, 0.02 * s))
            rec.internals("detections_overhead", k, t, ("u", "v", "w", "h"),
                          (width * (0.2 + 0.6 * (k % 16) / 15), height * 0.5, 24.0, 24.0))
            tfs = [(p, c, _rz(cmd[j] if j < len(cmd) else 0.0, 0.0 if j < 2 else 0.08, 0.1 if j < 2 else 0.0))
                   for j, (p, c) in enumerate(itertools.pairwise(ARM))]
            tfs += [("world", "overhead_camera", _rz(0.0, 0.25, 1.0)), ("tool", "gripper_camera", _rz(0.0, 0.0, 0.03))]
            rec.transforms(k, t, tfs)
        rec.log(periods - 1, (periods - 1) * ts, "INFO", "task", "run finished")
        summary = rec.close({"result": "ok"})
    return int(summary["messages_total"])


def write_loop_session(path: Path, seconds: float = 5.0) -> int:
    """Record `seconds` of the bench loop's channels at their rates (see the module docstring); the message count."""
    from benchmarks.recording import RATE, camera_frames, loop_recording

    run_info = {"clock": "lockstep", "seed": 0, "rate_hz": RATE, "driver": "synthetic",
                "table": {"centre": [0.25, 0.0], "size": [0.8, 1.0]},
                "objects": [{"name": "red cube", "position": [0.30, 0.10, 0.0]},
                            {"name": "blue sphere", "position": [0.28, -0.12, 0.0]}]}
    attachments = {"bench.toml": "[driver]\nkind = 'synthetic'\n", "scenario.toml": "[task]\nobjects = 2\n"}
    periods = round(seconds * RATE)
    with Recorder(path, run_info=run_info, attachments=attachments, queue_size=16 * periods + 64) as rec:
        for _ in loop_recording(rec, periods, camera_frames(8)):
            pass
        summary = rec.close({"result": "ok"})
    return int(summary["messages_total"])


def run(repeats: int = 3, seconds: float = 5.0) -> dict[str, float]:
    """Run the benchmark; returns median replay speed as multiples of real time."""
    from recordings.replay import load_recording, replay_to_rerun

    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "session.mcap", Path(tmp) / "session.rrd"
        count = write_loop_session(src, seconds=seconds)
        replay_to_rerun(load_recording(src), save=out)  # warm-up, untimed
        total, convert = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            recording = load_recording(src)
            t1 = time.perf_counter()
            replay_to_rerun(recording, save=out)
            t2 = time.perf_counter()
            total.append(t2 - t0)
            convert.append(t2 - t1)
    return {
        "read_and_replay_x_realtime": seconds / statistics.median(total),
        "replay_only_x_realtime": seconds / statistics.median(convert),
        "read_and_replay_ms": 1e3 * statistics.median(total),
        "messages": float(count),
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:28s} {value:9.2f}")
