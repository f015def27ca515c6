"""Fuzz targets: the bench and scenario loaders (hil/run/config.py) on damaged copies of the built-in files.

Each input is one built-in bench file (load_bench) or scenario file (load_scenario) damaged by
toml_mutate.py, written over one file in a memory-backed directory (the loaders take paths).
Documented: BenchConfigError (ConfigFileError is one). Oracle: a file that loads has passed its
validation, so spot checks of the result hold (finite positive periods and focal lengths, cameras
within their ranges, joint limits in order, time limits and servo settings in range, a seed numpy
takes).
"""

from __future__ import annotations

import math
import random
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from benchmarks.fuzzing.toml_mutate import TomlMutator
from hil.run.config import BenchConfig, ScenarioConfig, load_bench, load_scenario
from hil.run.config_files import BenchConfigError, builtin_config, load_toml

BENCH_FILES = ("pulse_card_5dof.toml", "dynamixel_5dof.toml", "can_5dof.toml", "can_ra605.toml")
SCENARIO_FILES = ("pick_place_default.toml", "pan_servo.toml")


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def check_bench(bench: BenchConfig) -> None:
    """GarbageAccepted unless the loaded bench passes the spot checks."""
    problems = []
    if not (_finite(bench.period_s) and bench.period_s > 0):
        problems.append(f"period_s {bench.period_s}")
    for cam in (bench.overhead, bench.gripper):
        if not (16 <= cam.width <= 16384 and 16 <= cam.height <= 16384 and _finite(cam.fx, cam.fy, cam.cx, cam.cy,
                                                                                    *cam.distortion, cam.latency_s)
                and cam.fx > 0 and cam.fy > 0):
            problems.append(f"camera {cam}")
    if not (bench.record_every >= 1 and _finite(bench.stale_after_s, bench.max_joint_step, bench.table_margin)
            and bench.stale_after_s > 0 and bench.max_joint_step > 0 and bench.table_margin >= 0):
        problems.append("cameras/limits")
    from drivers import make_driver

    joints = make_driver(bench.driver, "[driver]").joints
    if not joints or not all(_finite(j.lower, j.upper, j.max_velocity, j.resolution) and j.lower < j.upper
                             and j.max_velocity > 0 and j.resolution > 0 for j in joints):
        problems.append(f"joints {joints}")
    if not _finite(bench.arm.ready.x, bench.arm.ready.y, bench.arm.ready.z, bench.arm.ready.yaw):
        problems.append(f"ready {bench.arm.ready}")
    if problems:
        raise GarbageAccepted(f"a bench file loaded with {'; '.join(problems)}")


def check_scenario(scenario: ScenarioConfig) -> None:
    """GarbageAccepted unless the loaded scenario passes the spot checks."""
    problems = []
    if scenario.state_timeout_periods < 1 or scenario.max_periods < 1 or scenario.job not in ("pick_place", "servo"):
        problems.append("limits or job")
    try:
        np.random.default_rng(scenario.seed)
    except (ValueError, TypeError) as exc:
        problems.append(f"seed {scenario.seed}: {exc}")
    s = scenario.servo
    if not (0 < s.radius <= 0.5 and 1 <= s.lines <= 64 and 1 <= s.count <= 64 and s.max_steps >= 1
            and _finite(s.tolerance_px, s.plane_z, *s.goal) and s.tolerance_px > 0):
        problems.append(f"servo {s}")
    if problems:
        raise GarbageAccepted(f"a scenario file loaded with {'; '.join(problems)}")


def _fuzz(name: str, files: tuple[str, ...], load: Callable[[Path], Any], check: Callable[[Any], None],
          count: int, seed: int, watchdog: Watchdog | None) -> Tally:
    rng = random.Random(seed)
    mutator = TomlMutator(rng)
    tally = Tally(name, watchdog)
    sources = [(load_toml(builtin_config(f)), builtin_config(f).read_text()) for f in files]
    shm = Path("/dev/shm")
    with tempfile.TemporaryDirectory(prefix="fuzz-config-", dir=shm if shm.is_dir() else None) as tmp:
        path = Path(tmp) / "input.toml"
        for _ in range(count):
            table, text = rng.choice(sources)
            data = mutator.mutate(table, text)

            def parse(data: bytes = data) -> bool:
                path.write_bytes(data)
                check(load(path))
                return True

            tally.feed(parse, (BenchConfigError,), data.decode(errors="replace"))
    return tally


def fuzz_bench(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` damaged bench files through load_bench."""
    return _fuzz("bench_loader", BENCH_FILES, load_bench, check_bench, count, seed, watchdog)


def fuzz_scenario(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` damaged scenario files through load_scenario."""
    return _fuzz("scenario_loader", SCENARIO_FILES, load_scenario, check_scenario, count, seed, watchdog)
