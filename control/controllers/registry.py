"""Controllers chosen by name, as drivers are (drivers/registry.py).

The scenario file's `[scenario] controller` names one. Built-in controllers register here;
third-party packages add theirs under the `hil.controllers` entry-point group (name = controller
name, value = `module:ControllerClass`).
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import entry_points

from control.controllers.interface import Controller, ControllerSetup

ENTRY_POINT_GROUP = "hil.controllers"

#: Built-in controllers: name -> "module:class" (a `Controller` subclass).
BUILTIN_CONTROLLERS: dict[str, str] = {
    "hardware_aware": "control.controllers.tsai:TsaiHardwareAware",
    "ideal": "control.controllers.tsai:TsaiIdeal",
    "ibvs": "control.controllers.pan:IbvsController",
    "fcmac_ts": "control.controllers.pan:FcmacTsController",
    "cmac": "control.controllers.pan:CmacController",
}


class UnknownController(ValueError):
    """No controller of that name is registered (the message lists the ones that are)."""


def available_controllers() -> list[str]:
    """Names of every controller `make_controller` can build."""
    return sorted(set(BUILTIN_CONTROLLERS) | {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def controller_class(name: str) -> type[Controller]:
    """The controller class registered as `name` (built-in first, then the entry points)."""
    if name in BUILTIN_CONTROLLERS:
        module, _, attr = BUILTIN_CONTROLLERS[name].partition(":")
        cls = getattr(import_module(module), attr)
    else:
        found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not found:
            raise UnknownController(f"unknown controller {name!r}; available: {', '.join(available_controllers())}")
        cls = found[0].load()
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise UnknownController(f"controller {name!r} is {cls!r}, not a control.controllers.Controller subclass")
    return cls


def make_controller(name: str, setup: ControllerSetup) -> Controller:
    """Build the controller registered as `name` for the bench `setup` describes."""
    return controller_class(name)(setup)
