"""Controllers behind one interface, chosen by name (`make_controller`); see interface.py."""

from control.controllers.interface import (
    TASK_KINDS,
    Controller,
    ControllerInput,
    ControllerOptionError,
    ControllerOutput,
    ControllerSetup,
    Event,
    Internal,
    Task,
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
    "TASK_KINDS",
    "Controller",
    "ControllerInput",
    "ControllerOptionError",
    "ControllerOutput",
    "ControllerSetup",
    "Event",
    "Internal",
    "Task",
    "UnknownController",
    "available_controllers",
    "controller_class",
    "make_controller",
]
