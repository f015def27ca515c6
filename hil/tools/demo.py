"""`make demo` for the foundation: the driver against the emulated pulse card.

Opens the emulated card through the real pty exactly as a lab PC opens /dev/ttyUSB0,
moves every joint through a short joint-space trajectory and back, and prints what was
commanded, what the (quantised) joints measured, and the protocol counters.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from drivers import make_driver
from drivers.pacing import Pacer
from drivers.pulse_card import PulseCardDriver
from hil.emulated.arm import emulated_arm
from hil.run.config_files import BenchConfigError, builtin_config, driver_entry, load_toml
from hil.run.trajectory import min_jerk
from sim_backends.pulse_card.arm import EmulatedPulseCardArm

DEMO_PERIOD = 0.02  # s, the control period Ts
DEMO_POSE = np.radians([40.0, 25.0, -35.0, 30.0, 90.0])


def run_demo(bench: Path | None = None, device: str | None = None, out: TextIO = sys.stdout) -> int:
    """Run the foundation demo on the emulated card, or on the card at `device`; returns the exit code."""
    path = bench or builtin_config("pulse_card_5dof.toml")
    entry = driver_entry(load_toml(path), path)
    with contextlib.ExitStack() as stack:
        emulator: EmulatedPulseCardArm | None = None
        if device is None:
            arm, made = stack.enter_context(emulated_arm(entry))
            if not isinstance(arm, EmulatedPulseCardArm) or not isinstance(made, PulseCardDriver):
                raise BenchConfigError(f"{path}: the demo drives a pulse card, not {type(made).__name__}")
            emulator, driver = arm, made
            device = emulator.device
        else:
            made = stack.enter_context(make_driver(entry, device))
            if not isinstance(made, PulseCardDriver):
                raise BenchConfigError(f"{path}: the demo drives a pulse card, not {type(made).__name__}")
            driver = made
            driver.configure()
            driver.enable()
        info = driver.describe()
        print(f"pulse card {info['model']} s/n {info['serial_number']:#x} fw {info['firmware_version']} "
              f"on {device} ({'lockstep' if info['lockstep'] else 'real-time'})", file=out)
        start = driver.read().positions
        goal = DEMO_POSE[: len(driver.joints)]
        path_out = min_jerk(start, goal, 2.0, DEMO_PERIOD)
        path_back = min_jerk(goal, start, 2.0, DEMO_PERIOD)
        # A lockstep card integrates each period as it arrives; a real card (or a real-time
        # emulator) runs on its own clock, so the host paces its MOVEs at the period.
        pace = None if info["lockstep"] else Pacer(DEMO_PERIOD)
        settle = path_back[-1]
        rows = []
        for k, target in enumerate(np.vstack([path_out, path_back, np.tile(settle, (10, 1))])):
            if pace is not None:
                pace.wait()
            driver.write(target, DEMO_PERIOD)
            state = driver.read()
            if k % 25 == 24 or k == len(path_out) - 1:
                rows.append((k + 1, state.stamp, target, state.positions))
        if pace is not None:
            time.sleep(3 * DEMO_PERIOD)  # let the queued segments finish
            state = driver.read()
        driver.stop()
        _print_table(driver, rows, out)
        print("final: joint      commanded_deg  measured_deg  error_steps  card_counter", file=out)
        for i, joint in enumerate(driver.joints):
            err = (settle[i] - state.positions[i]) / joint.resolution
            cmd_deg, meas_deg = math.degrees(settle[i]), math.degrees(state.positions[i])
            counter = str(emulator.emulator.card.axes[i].position) if emulator else "-"
            print(f"       {joint.name:<11}{cmd_deg:>13.4f}{meas_deg:>14.4f}{err:>13.2f}{counter:>14}", file=out)
        print("protocol: " + ", ".join(f"{k}={v}" for k, v in driver.counters.as_dict().items()), file=out)
        print("steps below the card's minimum pulse rate are truncated to zero, so a joint can rest up to "
              "min_velocity x Ts away from its target (the paper's velocity quantisation).", file=out)
    return 0


def _print_table(driver: PulseCardDriver, rows: list, out: TextIO) -> None:
    names = "  ".join(f"{j.name:>21}" for j in driver.joints)
    print(f"period  card_s  {names}", file=out)
    print(f"{'':16}" + "  ".join(f"{'cmd_deg':>10} {'meas_deg':>10}" for _ in driver.joints), file=out)
    for k, stamp, target, measured in rows:
        cells = "  ".join(
            f"{math.degrees(c):>10.3f} {math.degrees(m):>10.3f}" for c, m in zip(target, measured, strict=True)
        )
        print(f"{k:>6}  {stamp:>6.2f}  {cells}", file=out)
