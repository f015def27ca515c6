"""Benchmark: the Dynamixel driver's per-period bus cycle through the pty, against the emulated bus.

One cycle is the driver's own per-period path: `write()` (ONE Sync Write of Goal Position to the
6 servos: 5 joints and the gripper, whose target changes every cycle so that it is in the packet)
then `read()` (ONE Fast Sync Read, or a plain Sync Read, of the 16-byte state block from the 6).
The emulated bus runs in a child process, so `time.process_time()` of this process is the host
driver's CPU alone. Figures are medians over repeated runs, for the Fast Sync Read (`fast_*`) and
the plain Sync Read (`sync_*`), next to the wire time of the same bytes at 1 Mbps and 4 Mbps (10
bits a byte, plus each status packet's Return Delay Time), and the ratio of host CPU to the 1 Mbps
wire time (target: at most 15%).
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import statistics
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

N_SERVOS = 6
STATE_BYTES = 16  # Realtime Tick .. Present Position (the driver's STATE_LENGTH)


def _serve(conn: Connection) -> None:
    """Child process: the emulated bus until the parent says stop."""
    from sim_backends.dynamixel import DynamixelBusEmulator, ServoSpec

    with DynamixelBusEmulator([ServoSpec(i) for i in range(1, N_SERVOS + 1)], mode="lockstep") as emu:
        conn.send(emu.device_path)
        conn.recv()


def wire_bytes(fast: bool, n: int = N_SERVOS, length: int = STATE_BYTES) -> dict[str, int]:
    """Bytes on the wire of one cycle: the Sync Write, the Sync Read instruction, the replies."""
    sync_write = 14 + n * (1 + 4)  # header 4, ID, LEN 2, INST, address 2, length 2, n x (ID + 4), CRC 2
    sync_read = 14 + n  # ... address 2, length 2, n IDs, CRC 2
    replies = 8 + n * (length + 4) if fast else n * (11 + length)
    return {"sync_write": sync_write, "sync_read": sync_read, "replies": replies,
            "total": sync_write + sync_read + replies}


def wire_time_s(total_bytes: int, baudrate: int, status_packets: int, return_delay_s: float = 0.0) -> float:
    """Wire time of `total_bytes` at `baudrate` (10 bits a byte) plus one Return Delay a status packet."""
    return total_bytes * 10 / baudrate + status_packets * return_delay_s


def _measure(cycle: Any, count: int) -> tuple[float, float]:
    cycle()  # warm
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(count):
        cycle()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return count / wall, cpu / count


def _session(fast: bool, count: int, repeats: int) -> tuple[float, float, bool, float]:
    """(cycles/s, host CPU s/cycle, Fast Sync Read used throughout, return delay s) of one emulated bus."""
    from drivers import make_driver
    from hil.run.config_files import builtin_config, driver_entry, load_toml

    path = builtin_config("dynamixel_5dof.toml")
    entry = copy.deepcopy(driver_entry(load_toml(path), path))
    entry["fast_sync_read"] = fast
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    server = ctx.Process(target=_serve, args=(child,), daemon=True)
    server.start()
    rates, cpus = [], []
    try:
        driver: Any = make_driver(entry, parent.recv())
        driver.configure()
        driver.enable()
        targets = np.zeros(len(driver.joints))
        k = [0]

        def cycle() -> None:
            k[0] += 1
            targets[:] = 0.3 * np.sin(0.01 * k[0])
            driver.write(targets, 0.02, gripper=0.5 + 0.01 * (k[0] & 1))  # a new jaw target: all 6 servos
            driver.read()

        for _ in range(repeats):
            r, c = _measure(cycle, count)
            rates.append(r)
            cpus.append(c)
        used = driver.fast_sync_read and driver.counters.fast_read_fallbacks == 0
        return_delay = driver.config.return_delay
        driver.stop()
        driver.close()
    finally:
        parent.send("stop")
        server.join(timeout=10)
        if server.is_alive():
            server.terminate()
    return statistics.median(rates), statistics.median(cpus), used, return_delay


def run(count: int = 1000, repeats: int = 5) -> dict[str, float]:
    """Run the benchmark (Fast Sync Read, then plain Sync Read); returns figures by name."""
    figures: dict[str, float] = {}
    for prefix, fast in (("fast", True), ("sync", False)):
        rate, cpu, used, return_delay = _session(fast, count, repeats)
        wire = wire_bytes(fast)
        packets = 1 if fast else N_SERVOS
        wire_1m = wire_time_s(wire["total"], 1_000_000, packets, return_delay)
        wire_4m = wire_time_s(wire["total"], 4_000_000, packets, return_delay)
        figures.update({
            f"{prefix}_cycles_per_s": rate,
            f"{prefix}_host_cpu_us": cpu * 1e6,
            f"{prefix}_wire_bytes": float(wire["total"]),
            f"{prefix}_wire_us_1mbps": wire_1m * 1e6,
            f"{prefix}_wire_us_4mbps": wire_4m * 1e6,
            f"{prefix}_cpu_vs_1mbps_pct": 100.0 * cpu / wire_1m,
            f"{prefix}_cpu_vs_4mbps_pct": 100.0 * cpu / wire_4m,
        })
        if fast:
            figures["fast_read_all_periods"] = float(used)  # 1: no period fell back to Sync Read
    return figures
