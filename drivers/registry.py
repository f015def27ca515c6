"""Drivers chosen by name, as python-can chooses bus interfaces.

Built-in drivers register here; third-party packages add theirs under the `hil.drivers`
entry-point group (name = driver name, value = `module:factory`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module
from importlib.metadata import entry_points
from typing import Any

from drivers.base import ArmDriver
from drivers.errors import ConfigError

DriverFactory = Callable[[Mapping[str, Any], str], ArmDriver]

#: Built-in drivers: name -> "module:callable(entry, device) -> ArmDriver".
BUILTIN_DRIVERS: dict[str, str] = {
    "pulse_card": "drivers.pulse_card.driver:PulseCardDriver.from_config",
    "dynamixel": "drivers.dynamixel.driver:DynamixelDriver.from_config",
    "can_arm": "drivers.can_arm.driver:CanArmDriver.from_config",
}


def available_drivers() -> list[str]:
    """Names of every driver that `make_driver` can build."""
    names = set(BUILTIN_DRIVERS)
    names.update(ep.name for ep in entry_points(group="hil.drivers"))
    return sorted(names)


def _load(target: str) -> DriverFactory:
    module, _, attr = target.partition(":")
    obj: Any = import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def make_driver(entry: Mapping[str, Any], device: str) -> ArmDriver:
    """Build the driver named by `entry["driver"]` for `device` (a path or pyserial URL).

    The driver is returned UNCONFIGURED and closed: nothing touches the device until
    `open()` or `configure()`.
    """
    name = entry.get("driver")
    if not isinstance(name, str):
        raise ConfigError(device, "driver entry has no 'driver' name")
    if name in BUILTIN_DRIVERS:
        factory = _load(BUILTIN_DRIVERS[name])
    else:
        found = [ep for ep in entry_points(group="hil.drivers") if ep.name == name]
        if not found:
            raise ConfigError(
                device, f"unknown driver {name!r}; available: {', '.join(available_drivers())}"
            )
        factory = found[0].load()
    return factory(entry, device)
