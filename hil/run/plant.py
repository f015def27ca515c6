"""The plant: the world the arm works in, as the run loop needs it, and the physical one.

The loop asks a `Plant` for the true joint state (for the recorded tool pose and the world's
physics), the two cameras and the clock their frames are stamped on, to advance the world one
period once the arm has moved, and to judge where a released object went. It never asks whether
the plant is emulated: `hil.emulated.plant.EmulatedPlant` simulates the world behind the emulated
arm's real transport; `PhysicalPlant` is a real arm on a real table, whose best knowledge of the
arm is its measured state and which cannot see where an object really fell. The bench file's
`[bench] kind` chooses one from `PLANTS`.
"""

from __future__ import annotations

import contextlib
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from typing import Any, ClassVar

import numpy as np

from drivers import ArmDriver, JointState, make_driver
from drivers.cameras import Camera
from hil.run.cameras import camera_clock, open_physical_cameras
from hil.run.config import BenchConfig
from hil.run.tasks import hole_of
from sim_backends.workcell import WorkCell

#: bench kind -> "module:Plant subclass"
PLANTS: dict[str, str] = {
    "emulated": "hil.emulated.plant:EmulatedPlant",
    "physical": "hil.run.plant:PhysicalPlant",
}


@dataclass(frozen=True)
class Judgement:
    """Where a released object went: into `hole` ("" for nowhere), `correct` when that is its own
    hole, who judged (`world`: the simulated ground truth; `controller`: its own view) and why."""

    object: str
    hole: str
    correct: bool
    judged_by: str
    reason: str

    def summary(self) -> dict[str, Any]:
        """The placement entry of the run's summary JSON (a contract: object, hole, correct, judged_by)."""
        return {"object": self.object, "hole": self.hole, "correct": self.correct, "judged_by": self.judged_by}


class Plant(ABC):
    """What the run loop needs from the world (SI units; camera poses are 4x4 world_from_camera).

    Built in two steps so that a camera that cannot be opened is refused before the arm is touched:
    the constructor opens the cameras, `connect` the arm (closed by the same exit stack).
    `overhead_pose` is the overhead camera's pose when the plant knows it (None: the table
    calibration solves it). Class attributes: `wall_clock_only` (the plant runs in real time, never
    lockstep), `trains_missing_model` (a missing shape model may be trained on the spot),
    `ground_truth` (`true_joints` and the world are the truth, not a measurement) and
    `takes_fault_plans` (its arm and cameras produce a fault plan's faults: hil/run/fault_plan.py).
    """

    wall_clock_only: ClassVar[bool] = False
    trains_missing_model: ClassVar[bool] = False
    ground_truth: ClassVar[bool] = False
    takes_fault_plans: ClassVar[bool] = False
    overhead: Camera
    gripper: Camera
    overhead_pose: np.ndarray | None = None

    def __init__(self, bench: BenchConfig, cell: WorkCell, stack: contextlib.ExitStack, *, seed: int = 0,
                 now: Callable[[], float] = time.monotonic) -> None:
        """`seed` seeds what the plant simulates; `now` is the bench clock (simulated time in lockstep)."""
        self.bench, self.cell, self.stack, self.seed, self.now = bench, cell, stack, seed, now
        self.driver: ArmDriver | None = None

    @abstractmethod
    def connect(self, *, realtime: bool, faults: Any = None) -> ArmDriver:
        """Open the arm: its driver configured and ACTIVE (closed by the stack)."""

    @property
    @abstractmethod
    def device(self) -> str:
        """What the arm is reached through, for the run's metadata and messages."""

    @abstractmethod
    def camera_now(self) -> float:
        """Now, on the clock camera frames are stamped with [s]."""

    @abstractmethod
    def state_time(self, state: JointState) -> float:
        """When a measured state held, on the camera clock [s]."""

    @abstractmethod
    def true_joints(self, measured: JointState) -> np.ndarray:
        """The arm's real joint angles [rad]."""

    @abstractmethod
    def advance(self, tool: np.ndarray) -> None:
        """The world's share of one period, with the tool (4x4) where the true joints put it."""

    @abstractmethod
    def judge(self, name: str, done: bool) -> list[Judgement]:
        """The placements of object `name` since the last call (`done`: its task reached its end)."""

    def set_gripper_camera_pose(self, pose: Callable[[], np.ndarray]) -> None:  # noqa: B027 - optional hook
        """Where a rendered gripper camera looks from: a callable giving its 4x4 pose (a real one: unused)."""

    def inject(self, fault: str, joint: str | None = None) -> None:
        """Inject a device fault by name (a test and fault-campaign hook); refused by a plant without."""
        raise ValueError(f"{self.device}: a {self.bench.kind} arm takes no injected faults (asked for {fault!r})")

    def fault_names(self) -> tuple[str, ...]:
        """The device faults `inject` can produce (`takes_fault_plans` plants only)."""
        return ()

    def unplug(self) -> None:
        """Pull the arm's cable (a fault plan's `unplug`)."""
        raise ValueError(f"{self.device}: a {self.bench.kind} arm cannot be unplugged by the bench")

    def wire_fault(self, kind: str, count: int) -> None:
        """The next `count` frames of the arm's link lost or corrupted (hil/run/fault_plan.py WIRE_FAULTS)."""
        raise ValueError(f"{self.device}: a {self.bench.kind} arm's link takes no injected faults")

    def camera_fault(self, camera: str, kind: str, duration_s: float) -> None:
        """Make camera `camera` fail as `kind` (hil/run/fault_plan.py CAMERA_FAULTS) for `duration_s` [s]
        of bench time (0: to the end of the run)."""
        raise ValueError(f"{self.device}: a {self.bench.kind} bench's cameras take no injected faults")


def plant_class(kind: str) -> type[Plant]:
    """The plant for a bench of `kind` ("emulated" or "physical")."""
    module, _, attr = PLANTS[kind].partition(":")
    return getattr(import_module(module), attr)


class PhysicalPlant(Plant):
    """A real arm (the bench file's device) and real cameras: no ground truth but the measurements."""

    wall_clock_only = True

    def __init__(self, bench: BenchConfig, cell: WorkCell, stack: contextlib.ExitStack, *, seed: int = 0,
                 now: Callable[[], float] = time.monotonic) -> None:
        super().__init__(bench, cell, stack, seed=seed, now=now)
        cameras = open_physical_cameras(bench, stack)
        self.overhead, self.gripper = cameras["overhead"], cameras["gripper"]

    def connect(self, *, realtime: bool, faults: Any = None) -> ArmDriver:
        """Open the bench file's device with its driver, configure and enable it."""
        if faults is not None:
            raise ValueError(f"{self.device}: a physical arm takes no injected faults")
        driver = self.stack.enter_context(make_driver(self.bench.driver, self.bench.device))
        driver.configure()
        driver.enable()
        self.driver = driver
        return driver

    @property
    def device(self) -> str:
        """The device string of the bench file."""
        return self.bench.device

    def camera_now(self) -> float:
        """The host's monotonic clock (the grabber threads stamp frames on it)."""
        return camera_clock()

    def state_time(self, state: JointState) -> float:
        """The host time the state arrived."""
        return state.host_time

    def true_joints(self, measured: JointState) -> np.ndarray:
        """The best knowledge there is: the measured positions."""
        return measured.positions

    def advance(self, tool: np.ndarray) -> None:
        """The real world advances by itself."""

    def judge(self, name: str, done: bool) -> list[Judgement]:
        """No ground truth: the controller's view, released over the hole of the object's colour and
        shape when the task reached its end (`judged_by` says so)."""
        hole = hole_of(self.cell, name)
        reason = (f"{'released over' if done else 'not placed in'} {hole} (controller's view; "
                  "no ground truth on a physical bench)")
        return [Judgement(name, hole, done, "controller", reason)]
