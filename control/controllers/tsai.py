"""Tsai et al. 2015's hybrid switched reactive controller behind the bench's controller interface.

The task-level switching is `control.task.PickPlaceStateMachine` (Remarks 1-2: IBVS to pick, PBVS
to place, one state at a time); this class feeds it one `TaskObservation` per period and turns its
`TaskCommand` into a `ControllerOutput`. Two variants, by the reactive functions of Table V:
hardware-aware (eq. 7, registered as "hardware_aware") and ideal (eq. 6, "ideal").

The hardware-aware laws are made aware of THIS arm: each s_min is raised to at least the slowest
speed the arm moves at (`ControllerSetup.slowest_joint_speed`, times the lever arm for the tool
laws f1 and f2). Table V's s_min is above the stepper card's start rate (0.02 rad/s: 0.011 m/s at
the tool), so a stepper arm runs Table V as printed; a servo joint that moves one count (1.5 mrad)
per period or not at all (0.077 rad/s at 20 ms) never turned the wrist under f3's 0.025 rad/s.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Literal

import numpy as np

from control.controllers.interface import (
    Controller,
    ControllerInput,
    ControllerOutput,
    ControllerSetup,
    Event,
    Internal,
)
from control.kinematics import ToolPose, tool_pose
from control.reactive_laws import ReactiveStep
from control.task import (
    PickPlaceConfig,
    PickPlaceStateMachine,
    PickPlaceTask,
    TaskObservation,
    TaskState,
    jaw_reports,
)
from control.vision.pipeline import Detection, projection_orientation

_STATE_INDEX = {state._name_: i for i, state in enumerate(TaskState)}  # by name: an Enum's hash is a Python call
_TASK_FIELDS = ("state", "stationary_count", "periods_in_state", "object_seen", "error")
_ERROR_FIELDS = {"image_error": ("e_u", "e_v", "norm"), "world_error": ("e_x", "e_y", "e_z", "norm")}
_VELOCITY_FIELDS = ("vx", "vy", "vz", "omega")


def hardware_floors(config: PickPlaceConfig, slowest_joint_speed: float, lever_arm: float) -> PickPlaceConfig:
    """`config` with each hardware-aware s_min at least the arm's slowest speed (rad/s for the wrist
    law f3; times the lever arm, m/s, for f1 and f2)."""
    return dataclasses.replace(config, f1=config.f1.with_speed_floor(slowest_joint_speed * lever_arm),
                               f2=config.f2.with_speed_floor(slowest_joint_speed * lever_arm),
                               f3=config.f3.with_speed_floor(slowest_joint_speed))


class TsaiController(Controller):
    """One `PickPlaceStateMachine` per object on Table V's reactive functions of `kind`."""

    kind: ClassVar[Literal["hardware_aware", "ideal"]]
    vision_labels = "tsai"
    orientation = staticmethod(projection_orientation)
    travel_height = PickPlaceConfig.z_move

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        table_v = PickPlaceConfig.table_v(self.kind, state_timeout_periods=setup.state_timeout_periods,
                                          x_ref=setup.reference_pixel)
        self.config = hardware_floors(table_v, setup.slowest_joint_speed, setup.lever_arm)
        self.machine: PickPlaceStateMachine | None = None

    def begin(self, task: PickPlaceTask) -> None:
        """A fresh state machine for this object."""
        self.machine = PickPlaceStateMachine(task, self.config)

    def wants_view(self) -> bool:
        """Only ALIGN_OBJECT servos on the gripper camera (IBVS); every other state is PBVS."""
        return self.machine is not None and self.machine.state is TaskState.ALIGN_OBJECT

    def _sighting(self, detections: tuple[Detection, ...] | None) -> tuple[np.ndarray | None, float | None]:
        """The detection nearest X_ref: its pixel and (for a cube) its angle."""
        if not detections:
            return None, None
        x_ref = np.array(self.config.x_ref)
        best = min(detections, key=lambda d: float(np.hypot(*(np.array(d.centroid) - x_ref))))
        return np.array(best.centroid), best.angle

    def step(self, inp: ControllerInput) -> ControllerOutput:
        """Observe (tool pose where the accepted motion ends, jaw reports, the object), switch, command."""
        machine = self.machine
        assert machine is not None, "begin(task) first"
        pixel, angle = self._sighting(inp.detections)
        # the pose the accepted motion ends at: on a queueing real-time card that is ahead of positions
        tool = tool_pose(self.setup.arm, inp.planned)
        closed, open_ = jaw_reports(inp.gripper)  # the driver's measured closure, not the world's
        obs = TaskObservation(x_e=[tool.x, tool.y, tool.z], theta_e=tool.yaw, stationary=inp.stationary,
                              object_pixel=pixel, object_angle=angle, gripper_closed=closed, gripper_open=open_)
        command = machine.step(obs, inp.period_s)
        events: tuple[Event, ...] = ()
        if command.transition is not None:
            tr = command.transition
            level = "ERROR" if tr.to_state is TaskState.FAILED else "INFO"
            events = (Event(level, f"{tr.from_state.name} -> {tr.to_state.name}: {tr.reason}"),)
        st = command.internals
        err = st.reactive.position_error_norm if st.reactive is not None else 0.0
        internals = [Internal("task", _TASK_FIELDS, (_STATE_INDEX[st.state._name_], st.stationary_count,
                                                     st.periods_in_state, float(st.object_seen), float(err)))]
        if st.reactive is not None:
            internals += _reactive_internals(st.reactive)
        state = machine.state
        if state.terminal:
            return ControllerOutput(command.gripper, "done" if state is TaskState.DONE else "failed", state.name,
                                    internals=tuple(internals), events=events)
        step = st.reactive
        if step is not None and step.speed == 0.0 and step.angular_velocity == 0.0:
            # Inside every dead band the law commands no motion: hold where the accepted motion
            # ends. Re-solving IK from a quantised pose would not: its pitch is a count off -90
            # deg, the exact solution rounds a count away, and on a coarse arm (a servo count of
            # 0.088 deg) the joints then alternate between two solutions and never come to rest.
            return ControllerOutput(command.gripper, "running", state._name_, joints=inp.planned,
                                    internals=tuple(internals), events=events)
        pose = command.pose
        return ControllerOutput(command.gripper, "running", state._name_,  # .name: the member's _name_
                                pose=ToolPose(pose.x, pose.y, pose.z, pose.yaw),
                                internals=tuple(internals), events=events)


def _reactive_internals(step: ReactiveStep) -> list[Internal]:
    """The reactive law's internals on the recording's contract groups (what replay plots)."""
    group = "image_error" if step.mode == "ibvs" else "world_error"
    return [Internal(group, _ERROR_FIELDS[group], (*step.position_error.tolist(), step.position_error_norm)),
            Internal("reactive_velocity", _VELOCITY_FIELDS, (*step.velocity.tolist(), step.angular_velocity))]


class TsaiHardwareAware(TsaiController):
    """Table V's hardware-aware reactive functions (eq. 7, Fig. 13): s_min beats the quantisation."""

    name = "hardware_aware"
    kind = "hardware_aware"


class TsaiIdeal(TsaiController):
    """Table V's ideal reactive functions (eq. 6, Fig. 12): no s_min, to show the stall it causes."""

    name = "ideal"
    kind = "ideal"
