"""The one interface every controller of the bench implements (ros2_control's controller, in miniature).

A controller never touches a transport, a clock or a file. Once per run it gets a
`ControllerSetup` (the arm it drives, in SI units); per object a `PickPlaceTask`; per control
period a `ControllerInput` (the measured joint state with `planned`, and the gripper camera's
detections when it asked for them) and it returns a `ControllerOutput`: a desired tool pose (the
bench solves the arm's IK) or joint targets, the gripper command, and named internals the bench
records. Controllers are chosen by name from the scenario file (`control.controllers.registry`).
"""

from __future__ import annotations

import operator
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from control.frozen_init import fast_frozen_init
from control.kinematics import DHArm, ToolPose
from control.servo_task import ServoTask
from control.task import GripperCommand, PickPlaceTask
from control.vision.pipeline import Detection

Status = Literal["running", "done", "failed"]
OrientationEstimator = Callable[..., Any]
#: what a controller is given to do: one pick-and-place, or one visual servo to a desired image
Task = PickPlaceTask | ServoTask
#: the task kinds a scenario's job hands out (`Controller.task_kind`)
TASK_KINDS: tuple[str, ...] = ("pick_place", "servo")


class ControllerOptionError(ValueError):
    """A scenario's [controller] option is unknown, mistyped or out of range (one line)."""


@dataclass(frozen=True)
class ControllerSetup:
    """What a controller learns once about the bench it drives (SI units, pixels).

    `arm` is the D-H model (forward kinematics of the tool); `period_s` the control period Ts;
    `slowest_joint_speed` [rad/s] the slowest non-zero speed of the arm's coarsest joint (below it a
    command is truncated to no motion: a stepper's start rate, a servo's one count per period);
    `lever_arm` [m per rad] how far the tool moves per radian of any one joint, at most;
    `reference_pixel` [px] where an object right under the jaws appears in the gripper camera at the
    travel height; `state_timeout_periods` how long one step of the task may last; `options` the
    scenario's [controller] settings, as `Controller.parse_options` returned them; `camera_matrix`
    (3x3 K [px]) and `tool_from_camera` (4x4, the hand-eye transform) describe the gripper camera.
    """

    arm: DHArm
    period_s: float
    joint_names: tuple[str, ...]
    slowest_joint_speed: float
    lever_arm: float
    reference_pixel: tuple[float, float]
    state_timeout_periods: int = 1500
    options: Any = None
    camera_matrix: np.ndarray | None = None
    tool_from_camera: np.ndarray | None = None


@fast_frozen_init
@dataclass(frozen=True, eq=False)
class ControllerInput:
    """One period's measurements: joint state [rad, rad/s] and jaw closure (0 open .. 1 closed, None
    without a gripper); `planned` is where the motion the device accepted ends (a queueing device
    runs ahead of `positions`); `detections` are the gripper camera's detections of the task's
    object, re-expressed at the pose the next command starts from (None when not asked for).
    A servo task's input has `features` instead: (N, 2) [px] in the task's label order, and on an
    emulated bench `feature_depths` (N,) [m], the true depths (None where the bench cannot know)."""

    period: int
    time: float
    period_s: float
    positions: np.ndarray
    velocities: np.ndarray
    planned: np.ndarray
    gripper: float | None
    detections: tuple[Detection, ...] | None = None
    features: np.ndarray | None = None
    feature_depths: np.ndarray | None = None

    @property
    def stationary(self) -> bool:
        """At rest: no joint moving and nothing queued in the device (planned == positions)."""
        velocities, planned, positions = self.velocities, self.planned, self.positions
        if (type(velocities) is type(planned) is type(positions) is np.ndarray and planned.shape == positions.shape
                and velocities.ndim == planned.ndim == 1
                and velocities.dtype == planned.dtype == positions.dtype == np.float64):
            # the same comparisons on a few floats (no cast between dtypes to mind)
            return (not any(velocities.tolist())  # every one == 0.0 (a NaN is truthy, and not == 0.0)
                    and all(map(operator.eq, planned.tolist(), positions.tolist())))
        return bool((velocities == 0.0).all() and np.array_equal(planned, positions))


@fast_frozen_init
@dataclass(frozen=True)
class Internal:
    """A named group of numbers to record this period (`/controller/<group>`)."""

    group: str
    names: tuple[str, ...]
    values: tuple[float, ...]


@fast_frozen_init
@dataclass(frozen=True)
class Event:
    """Something the controller wants in the run's log: a level and a message."""

    level: Literal["INFO", "WARNING", "ERROR"]
    message: str


@fast_frozen_init
@dataclass(frozen=True, eq=False)
class ControllerOutput:
    """One period's command: exactly one of `pose` (desired tool pose) and `joints` (targets [rad])
    unless the task has ended (`status` done or failed: nothing is sent that period); the gripper
    command; `state` the controller's state name (for messages and the object's final state);
    `internals` and `events` to record."""

    gripper: GripperCommand
    status: Status
    state: str
    pose: ToolPose | None = None
    joints: np.ndarray | None = None
    internals: tuple[Internal, ...] = ()
    events: tuple[Event, ...] = ()

    def __post_init__(self) -> None:
        if self.status == "running" and (self.pose is None) == (self.joints is None):
            raise ValueError("ControllerOutput: a running controller gives exactly one of pose and joints")


class Controller(ABC):
    """A controller: one task at a time (an object to pick and place, a start to servo from), one
    `step` per control period.

    Class attributes say what it needs from the bench: `task_kind`, the kind of task it does
    ("pick_place" or "servo", `TASK_KINDS`); `vision_labels`, the shape model's label set its
    detections use; `orientation`, the estimator of an object's angle in the image (None: no
    angle); `travel_height` [m], the tool height it looks down from with the gripper camera (the
    emulated camera mount is placed for it).
    """

    name: ClassVar[str]
    task_kind: ClassVar[str] = "pick_place"
    vision_labels: ClassVar[str]
    orientation: ClassVar[OrientationEstimator | None] = None
    travel_height: ClassVar[float]

    def __init__(self, setup: ControllerSetup) -> None:
        self.setup = setup

    @classmethod
    def parse_options(cls, options: Mapping[str, Any]) -> Any:
        """The scenario's [controller] table, checked (`ControllerOptionError`, one line) and in the
        form the controller keeps in `setup.options`; by default a controller takes none."""
        if options:
            raise ControllerOptionError(f"controller {cls.name!r} takes no options (got {', '.join(options)})")
        return None

    @classmethod
    def needs_ground_truth(cls, options: Any) -> bool:
        """Whether, with these parsed options, the controller needs the emulated bench's ground truth
        (the bench then refuses a physical one before the arm moves)."""
        return False

    @abstractmethod
    def begin(self, task: Task) -> None:
        """Start one task (a `PickPlaceTask` or a `ServoTask`, as `task_kind` says)."""

    @abstractmethod
    def wants_view(self) -> bool:
        """Whether this period's input must carry the gripper camera's detections (it costs a frame)."""

    @abstractmethod
    def step(self, inp: ControllerInput) -> ControllerOutput:
        """One control period."""
