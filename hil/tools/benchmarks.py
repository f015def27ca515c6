"""`hil bench`: run the benchmarks in benchmarks/ and print their figures."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from typing import TextIO

from benchmarks import (
    bench_run,
    calibrated_run,
    campaign,
    can_bus,
    controller_step,
    cube_angle,
    dynamixel_bus,
    fuzz_parsers,
    kinematics,
    orientation,
    pulse_card_roundtrip,
    recording,
    render,
    replay,
    servo_law,
    servo_models,
    servo_step,
    twin_run,
    vision_pipeline,
)
from hil.run.config_files import builtin_config

#: name -> (runner(quick) -> figures, one-line description)
BENCHMARKS: dict[str, tuple[Callable[[bool], dict[str, float]], str]] = {
    "pulse_card_roundtrip": (
        lambda quick: pulse_card_roundtrip.run(count=100 if quick else 500, repeats=3 if quick else 5),
        "MOVE/STATUS round trips through the pty, driver to emulated card (medians)",
    ),
    "dynamixel_bus": (
        lambda quick: dynamixel_bus.run(count=200 if quick else 1000, repeats=3 if quick else 5),
        "Dynamixel Sync Write + (Fast) Sync Read of 6 servos through the pty: cycles/s, host CPU vs wire time",
    ),
    "servo_law": (
        lambda quick: servo_law.run(count=2000 if quick else 20000, repeats=3 if quick else 5),
        "IBVS period on the RA605: IbvsLaw.step + JointVelocity.solve, 4 points (median and p99 us)",
    ),
    "servo_models": (
        lambda quick: servo_models.run(count=2000 if quick else 20000, repeats=3 if quick else 5),
        "FCMAC-T-S and CMAC predict, N = 8 features, M = 6 joints, K = 8 layers (median, p99 us)",
    ),
    "servo_step": (
        lambda quick: servo_step.run(lines=1 if quick else 2, repeats=3 if quick else 5),
        "time per servo step of IBVS, FCMAC-T-S and CMAC replaying one recorded run (us), vs Pan's 65/16 ms",
    ),
    "can_bus": (
        lambda quick: can_bus.run(count=200 if quick else 1000, repeats=3 if quick else 5),
        "CAN arm SYNC cycle, 6 CiA 402 drives: periods/s and CPU on the virtual bus and over socketcand, "
        "bus load at 1 Mbit/s",
    ),
    "kinematics": (
        lambda quick: kinematics.run(repeats=3 if quick else 5, count=300 if quick else 2000),
        "FK, Jacobian and IK per call, Tsai 5-DOF and HIWIN RA605 (median us)",
    ),
    "controller_step": (
        lambda quick: controller_step.run(repeats=3 if quick else 5, count=300 if quick else 2000,
                                          periods=100 if quick else 300),
        "reactive law + IK per step, and one closed-loop period on the emulated bench (median us)",
    ),
    "orientation": (
        lambda quick: orientation.run(repeats=3 if quick else 5, count=50 if quick else 200),
        "orientation estimate of a 100 px square blob: projection width, minAreaRect, moments (median ms)",
    ),
    "cube_angle": (
        lambda quick: cube_angle.run(views_per_cube=4 if quick else 12),
        "cube angle in the gripper camera within 3 deg of square: thresholded top face vs soft mask (|error| deg)",
    ),
    "render": (
        lambda quick: render.run(repeats=3 if quick else 5, count=50 if quick else 200),
        "rendering the work cell at 640x480, overhead and gripper cameras (median ms, fps)",
    ),
    "vision_pipeline": (
        lambda quick: vision_pipeline.run(repeats=3 if quick else 5, frames=30 if quick else 100),
        "per-frame vision on one core at 640x480: segment, classify, orient; S-FRA (median ms, fps)",
    ),
    "recording": (
        lambda quick: recording.run(repeats=3 if quick else 5, seconds=2.0 if quick else 5.0),
        "MCAP recording as the bench loop records (its Telemetry calls and rates, 640x480 frames): "
        "control-thread us per period, throughput, lost",
    ),
    "replay": (
        lambda quick: replay.run(repeats=3, seconds=2.0 if quick else 5.0),
        "MCAP -> Rerun replay conversion speed as a multiple of real time (median)",
    ),
    "bench_run": (
        lambda quick: bench_run.run(seeds=3 if quick else 20, realtime_seconds=5.0 if quick else 30.0),
        "`hil run` default scenario over seeds (all 8 placed, speed vs real time, lockstep, recording on); "
        "real-time loop at 100 Hz for 30 s (jitter ms, overruns, per 1,000 periods)",
    ),
    "bench_run_dynamixel": (
        lambda quick: bench_run.run(seeds=3 if quick else 10, realtime_seconds=0.0,
                                    bench=builtin_config("dynamixel_5dof.toml")),
        "`hil run --bench hil/configs/dynamixel_5dof.toml`: the default scenario over seeds on the emulated "
        "Dynamixel bus (all 8 placed, speed vs real time, lockstep, recording on)",
    ),
    "bench_run_can": (
        lambda quick: bench_run.run(seeds=3 if quick else 10, realtime_seconds=0.0,
                                    bench=builtin_config("can_5dof.toml")),
        "`hil run --bench hil/configs/can_5dof.toml`: the default scenario over seeds on the emulated CiA 402 "
        "drives (all 8 placed, speed vs real time, lockstep, recording on)",
    ),
    "campaign": (
        lambda quick: campaign.throughput((1, 2), seeds=2 if quick else 4, objects=1 if quick else None),
        "`hil campaign` throughput: runs per hour with 1 and 2 worker processes (default scenario, 8 objects; "
        "--quick: 2 seeds of its first object), and a fresh interpreter's import time",
    ),
    "fuzz_parsers": (
        lambda quick: fuzz_parsers.run(count=2000 if quick else 100_000,
                                       workers=1 if quick else min(2, os.cpu_count() or 1),
                                       progress=lambda line: print(line, file=sys.stderr, flush=True)),
        "seeded fuzzing of every parser that reads outside bytes: inputs, rejected, crashes, hangs per parser",
    ),
    "twin_run": (
        lambda quick: twin_run.run(("red_sphere",) if quick else ("red_sphere", "green_cube")),
        "`hil run` on the physical code path against `hil emulate bench` in its own process, real time "
        "(placed by the controller vs judged correct by the twin's world, jitter ms, overruns)",
    ),
    "calibrated_run": (
        lambda quick: calibrated_run.run(("red_sphere", "green_cube") if quick else ()),
        "`hil calibrate hand-eye` and `reference-pixel` rehearsed on the twin (mount error mm, reference pixel "
        "error px), then `hil run` on the calibrated bench file vs the uncalibrated one (placed of 8; --quick: 2)",
    ),
}


def run_benchmarks(names: list[str] | None, quick: bool, as_json: bool, out: TextIO = sys.stdout) -> int:
    """Run the named benchmarks (all by default) and print their figures."""
    chosen = names or list(BENCHMARKS)
    unknown = [n for n in chosen if n not in BENCHMARKS]
    if unknown:
        print(f"hil bench: unknown benchmark {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}",
              file=sys.stderr)
        return 2
    for name in chosen:
        runner, what = BENCHMARKS[name]
        figures = runner(quick)
        if as_json:
            print(json.dumps({"benchmark": name, **figures}), file=out)
        else:
            print(f"{name}: {what}", file=out)
            for key, value in figures.items():
                print(f"  {key:<28} {value:12.2f}", file=out)
    return 0
