"""Benchmark: the CAN arm driver's per-period SYNC cycle against 6 emulated CiA 402 drives.

One cycle is the driver's own per-period path: `write()` (one RPDO1 to each of the 6 drives: 5
joints and the gripper drive) then `read()` (one SYNC, then every drive's TPDO1 and TPDO2 collected).
Two transports: python-can's `virtual` bus with the drives in this process (so the CPU figure is
host and drives together), and socketcand over loopback TCP to `hil emulate can` in a child process
(the CPU figure is the host driver's alone). Figures are medians over repeated runs, next to the
bus load the same frames make on a 1 Mbit/s CAN bus per 20 ms period (CAN 2.0A frames: 47 + 8 x DLC
bits with the interframe space; `_stuffed` adds worst-case bit stuffing).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

DRIVES = 6
PERIOD_S = 0.02
#: one period's frames: DLC of each (6 RPDO1, SYNC, 6 TPDO1, 6 TPDO2), heartbeats apart
PERIOD_FRAMES = [6] * DRIVES + [0] + [6] * DRIVES + [8] * DRIVES


def frame_bits(dlc: int, stuffed: bool = False) -> int:
    """Bits one CAN 2.0A data frame of `dlc` bytes takes on the bus, interframe space included."""
    bits = 47 + 8 * dlc
    return bits + ((34 + 8 * dlc - 1) // 4 if stuffed else 0)


def bus_load_pct(bitrate: int = 1_000_000, period_s: float = PERIOD_S, heartbeat_s: float = 0.1,
                 stuffed: bool = False) -> float:
    """Percent of the bus one control period's frames (and the 7 heartbeats' share) occupy."""
    bits = sum(frame_bits(d, stuffed) for d in PERIOD_FRAMES)
    bits += (DRIVES + 1) * frame_bits(1, stuffed) * period_s / heartbeat_s
    return 100.0 * bits / (bitrate * period_s)


def _measure(driver: Any, count: int) -> tuple[float, float]:
    targets = np.zeros(len(driver.joints))

    def cycle(k: int) -> None:
        targets[:] = 0.2 * np.sin(0.01 * k)
        driver.write(targets, PERIOD_S)
        driver.read()

    cycle(0)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(1, count + 1):
        cycle(k)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return count / wall, cpu / count


def _virtual(count: int, repeats: int) -> tuple[float, float]:
    from hil.emulated.arm import default_driver_entry, emulated_arm

    rates, cpus = [], []
    with emulated_arm(default_driver_entry("can_5dof.toml"), period_s=PERIOD_S) as (_arm, driver):
        for _ in range(repeats):
            r, c = _measure(driver, count)
            rates.append(r)
            cpus.append(c)
    return statistics.median(rates), statistics.median(cpus)


def _socketcand(count: int, repeats: int) -> tuple[float, float]:
    from drivers import make_driver
    from hil.emulated.arm import default_driver_entry

    server = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "can", "--nodes", "1-6", "--mode", "lockstep"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rates, cpus = [], []
    try:
        assert server.stdout is not None
        device = server.stdout.readline().strip().removeprefix("device: ")
        with make_driver(default_driver_entry("can_5dof.toml"), device) as driver:
            driver.configure()
            driver.enable()
            for _ in range(repeats):
                r, c = _measure(driver, count)
                rates.append(r)
                cpus.append(c)
            driver.stop()
    finally:
        server.terminate()
        server.wait(timeout=10)
    return statistics.median(rates), statistics.median(cpus)


def run(count: int = 1000, repeats: int = 5) -> dict[str, float]:
    """Periods per second and CPU per period on both transports, and the bus load of one period."""
    v_rate, v_cpu = _virtual(count, repeats)
    s_rate, s_cpu = _socketcand(count, repeats)
    return {
        "virtual_periods_per_s": v_rate,
        "virtual_cpu_us_host_and_drives": v_cpu * 1e6,
        "socketcand_periods_per_s": s_rate,
        "socketcand_host_cpu_us": s_cpu * 1e6,
        "bus_load_pct_1mbps": bus_load_pct(),
        "bus_load_pct_1mbps_stuffed": bus_load_pct(stuffed=True),
        "frames_per_period": float(len(PERIOD_FRAMES)),
    }
