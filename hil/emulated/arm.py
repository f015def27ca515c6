"""An emulated arm in one call: the emulated device up behind its transport, the driver opened on it.

Whatever the bench file's driver is, `emulated_arm(entry)` starts its emulated far end by that name
(`sim_backends.emulated_arm.make_emulated_arm`) and builds the driver by the same name on the
device string it serves (`drivers.make_driver`), so nothing here knows a device kind.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from drivers import ArmDriver, make_driver
from hil.run.builtin_files import DEFAULT_BENCH_FILE
from hil.run.config_files import BenchConfigError, builtin_config, driver_entry, load_toml
from sim_backends.emulated_arm import EmulatedArm, EmulatedArmError, EmulatorOptions, make_emulated_arm


def default_driver_entry(bench_file: str = DEFAULT_BENCH_FILE) -> dict[str, Any]:
    """The [driver] table of a built-in bench file (default: the default bench's)."""
    path = builtin_config(bench_file)
    return driver_entry(load_toml(path), path)


@contextmanager
def emulated_arm(entry: Mapping[str, Any] | None = None, *, mode: str = "lockstep", period_s: float = 0.02,
                 faults: Any = None, seed: int = 0, enable: bool = True) -> Iterator[tuple[EmulatedArm, ArmDriver]]:
    """Start the emulated arm that `entry` (a [driver] table) describes and yield it with its driver,
    configured and (with `enable`) ACTIVE.

    Everything is closed on every exit path: driver first (it de-energises the arm), then the
    emulated device. A bad entry is a `BenchConfigError` (one line).
    """
    entry = dict(entry) if entry is not None else default_driver_entry()
    try:
        arm = make_emulated_arm(entry, EmulatorOptions(mode=mode, period_s=period_s, faults=faults, seed=seed))
    except EmulatedArmError as exc:
        raise BenchConfigError(str(exc)) from None
    with arm, make_driver(entry, arm.device) as driver:
        driver.configure()
        if enable:
            driver.enable()
        yield arm, driver
