"""Benchmark: command/status round trips through the pty against the emulated pulse card.

Reports medians over repeated runs (these machines are noisy): round trips per second for
STATUS and for a 5-axis MOVE, and the host thread's CPU time per round trip (the driver's
own cost, without the emulator thread).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from hil.emulated.arm import emulated_arm


def _measure(fn: Any, count: int) -> tuple[float, float]:
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    for _ in range(count):
        fn()
    wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
    return count / wall, cpu / count


def run(count: int = 500, repeats: int = 5) -> dict[str, float]:
    """Run the benchmark; returns figures by name."""
    status_rate, status_cpu, move_rate, move_cpu = [], [], [], []
    with emulated_arm() as (_arm, driver):
        targets = np.zeros(len(driver.joints))
        direction = [1.0]

        def move() -> None:
            targets[:] += direction[0] * 0.01
            if abs(targets[0]) > 0.5:
                direction[0] = -direction[0]
            driver.write(targets, 0.02)
            driver.read()

        def status() -> None:
            driver.read()

        for _ in range(repeats):
            r, c = _measure(status, count)
            status_rate.append(r)
            status_cpu.append(c)
            r, c = _measure(move, count)
            move_rate.append(r)
            move_cpu.append(c)
        driver.stop()
    return {
        "status_round_trips_per_s": statistics.median(status_rate),
        "status_host_cpu_us": statistics.median(status_cpu) * 1e6,
        "move_round_trips_per_s": statistics.median(move_rate),
        "move_host_cpu_us": statistics.median(move_cpu) * 1e6,
        "move_vs_50hz_loop": statistics.median(move_rate) / 50.0,
    }
