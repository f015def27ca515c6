"""The jobs a scenario may run (`[scenario] job`), by name: each checks what it can before the arm
moves (its constructor) and then drives the assembled loop (`run`)."""

from __future__ import annotations

from importlib import import_module
from typing import Any

#: job name -> "module:class"
JOBS: dict[str, str] = {
    "pick_place": "hil.run.pick_place_job:PickPlaceJob",
    "servo": "hil.run.servo_job:ServoJob",
}


def job_class(name: str) -> Any:
    """The job class registered as `name` (the scenario schema admits only these names)."""
    module, _, attr = JOBS[name].partition(":")
    return getattr(import_module(module), attr)
