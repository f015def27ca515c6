"""Controllers behind one interface, chosen by name (`make_controller`); see interface.py."""

from control.controllers.interface import (
    Controller,
    ControllerInput,
    ControllerOutput,
    ControllerSetup,
    Event,
    Internal,
)
from control.controllers.registry import (
    BUILTIN_CONTROLLERS,
    UnknownController,
    available_controllers,
    controller_class,
    make_controller,
)

__all__ = [
    "BUILTIN_CONTROLLERS",
    "Controller",
    "ControllerInput",
    "ControllerOutput",
    "ControllerSetup",
    "Event",
    "Internal",
    "UnknownController",
    "available_controllers",
    "controller_class",
    "make_controller",
]
