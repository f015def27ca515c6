"""The Tsai arm on the emulated pulse card with the simple point world: closed-loop runs.

One control period here is the data flow of ../shared/DESIGN.md in miniature: the gripper
camera (a pinhole projecting the world's points, posed by the arm's TRUE joint angles, read
from the emulated motors) -> reactive IBVS/PBVS law -> desired tool pose -> closed-form IK
-> joint step limit -> pulse-card driver -> emulated card (lockstep, whole steps, rates under
the start rate truncated) -> measured joint state. It reproduces Tsai et al.'s Figs. 12/13
and runs the pick-and-place state machine on one object.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from control.joint_safety import limit_step
from control.kinematics import TSAI_GEOMETRY, ToolPose, TsaiGeometry, forward, solve_tsai, tool_pose, tsai_arm, yaw_of
from control.reactive import ReactiveFunction
from control.reactive_laws import CUBE_PERIOD, DesiredPose, ReactiveStep, ibvs_step
from control.task import (
    GripperCommand,
    PickPlaceConfig,
    PickPlaceStateMachine,
    PickPlaceTask,
    TaskObservation,
    TaskState,
    gripper_closure,
    jaw_reports,
)
from drivers import ArmDriver, JointState
from hil.emulated.arm import default_driver_entry, emulated_arm
from hil.run.trajectory import min_jerk
from sim_backends.emulated_arm import EmulatedArm
from sim_backends.pinhole import GripperCameraMount, PinholeCamera, image_angle_of_square
from sim_backends.point_world import PointObject, PointWorld


@dataclass(frozen=True)
class PointBenchConfig:
    """Everything a point-world run needs besides the world itself."""

    ts: float = 0.02
    geometry: TsaiGeometry = TSAI_GEOMETRY
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    camera_above: float = 0.05
    z_move: float = 0.30
    x_ref: tuple[float, float] = (320.0, 320.0)
    max_joint_step: float = 0.05
    min_velocity: float | None = None
    """Override of every joint's start rate [rad/s] (None: the bench file's)."""

    def mount(self, object_z: float = 0.0) -> GripperCameraMount:
        """The camera mount that shows a point under the tool at Z_move on row x_ref[1]."""
        return GripperCameraMount.for_reference_pixel(self.camera, self.x_ref[1], self.camera_above,
                                                      self.z_move - object_z)


@dataclass
class ServoTrace:
    """Per-period record of a run (Corke style: plots and tests read it back)."""

    image_error: list[float] = field(default_factory=list)
    pixels: list[np.ndarray] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    moving: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)


class PointBench:
    """The emulated card, its driver, the world and the camera, stepped one period at a time."""

    def __init__(self, driver: ArmDriver, emulator: EmulatedArm, world: PointWorld,
                 config: PointBenchConfig) -> None:
        self.driver = driver
        self.emulator = emulator
        self.world = world
        self.config = config
        self.arm = tsai_arm(config.geometry)
        self.mount = config.mount()
        self.state: JointState = driver.read()

    # --- the world's view: true joint angles, camera ------------------------------------
    def true_q(self) -> np.ndarray:
        """The arm's real joint angles [rad]: the emulated motors' positions."""
        return self.emulator.true_joint_angles()

    def camera_pose(self) -> np.ndarray:
        """World pose of the gripper camera, from the true joint angles."""
        return self.mount.camera_pose(forward(self.arm, self.true_q()))

    def observe(self, obj: PointObject) -> tuple[np.ndarray | None, float | None]:
        """Pixel of the object's centre and, for a cube, its image orientation [rad]."""
        pose = self.camera_pose()
        pixel = self.config.camera.project(pose, obj.position)
        angle = image_angle_of_square(obj.yaw, pose) if obj.kind == "cube" and pixel is not None else None
        return pixel, angle

    # --- the controller's view: measured joints ------------------------------------------
    def tool(self) -> ToolPose:
        """Tool pose from the measured (quantised) joint angles."""
        return tool_pose(self.config.geometry, self.state.positions)

    def stationary(self) -> bool:
        """No joint moved in the last period."""
        return bool(np.all(self.state.velocities == 0.0))

    def true_closure(self) -> float:
        """The jaws' real closure: the emulated gripper motor's position (0.0 on an arm without one)."""
        closure = self.emulator.true_gripper_closure()
        return 0.0 if closure is None else closure  # no jaws: nothing is ever held

    def command(self, desired: DesiredPose, gripper: GripperCommand = "hold") -> None:
        """IK of the desired pose, joint step limit, one MOVE; then the world's period."""
        target = ToolPose(desired.x, desired.y, desired.z, desired.yaw)
        ik = solve_tsai(self.config.geometry, target, q_current=self.state.positions)
        if not ik.ok or ik.q is None:
            raise UnreachablePose(ik.reason)
        q_cmd, _ = limit_step(ik.q, self.state.positions, self.config.max_joint_step)
        self.write(q_cmd, gripper)

    def write(self, q: np.ndarray, gripper: GripperCommand = "hold") -> None:
        """One period: send joint and gripper targets, read the measured state, advance the world."""
        self.driver.write(q, self.config.ts, gripper=gripper_closure(gripper))
        self.state = self.driver.read()
        true = forward(self.arm, self.true_q())
        yaw = yaw_of(true)
        self.world.step(true[:3, 3], yaw, self.true_closure())

    def move_to(self, pose: ToolPose, duration: float = 2.0) -> None:
        """Joint-space minimum-jerk move to a tool pose (the approach before servoing)."""
        ik = solve_tsai(self.config.geometry, pose, q_current=self.state.positions)
        if not ik.ok or ik.q is None:
            raise UnreachablePose(ik.reason)
        for q in min_jerk(self.state.positions, ik.q, duration, self.config.ts):
            self.write(q)
        for _ in range(10):
            self.write(ik.q)


class UnreachablePose(Exception):
    """The controller asked for a pose the arm cannot reach; the run stops there."""


@contextmanager
def point_bench(world: PointWorld, config: PointBenchConfig | None = None,
                entry: Mapping[str, Any] | None = None) -> Iterator[PointBench]:
    """Start the emulated card, open the driver through the pty, yield the bench, tear down."""
    config = config or PointBenchConfig()
    entry = copy.deepcopy(dict(entry) if entry is not None else default_driver_entry())
    if config.min_velocity is not None:
        for joint in entry["joints"]:
            joint["min_velocity"] = config.min_velocity
    with emulated_arm(entry) as (emulator, driver):
        yield PointBench(driver, emulator, world, config)


def servo_to_point(bench: PointBench, target: PointObject, f1: ReactiveFunction, f3: ReactiveFunction,
                   periods: int) -> ServoTrace:
    """IBVS at Z_move towards the object seen by the gripper camera (Tsai Figs. 12/13)."""
    trace = ServoTrace()
    x_ref = np.array(bench.config.x_ref)
    for _ in range(periods):
        pixel, angle = bench.observe(target)
        if pixel is None:
            raise UnreachablePose(f"{target.name} left the gripper camera's view")
        tool = bench.tool()
        step: ReactiveStep = ibvs_step(x_ref, pixel, angle or 0.0, 0.0, tool.position, tool.yaw, f1, f3,
                                       bench.config.ts, period=CUBE_PERIOD)
        desired = step.desired
        bench.command(DesiredPose(desired.x, desired.y, bench.config.z_move, desired.yaw))
        trace.image_error.append(step.position_error_norm)
        trace.pixels.append(pixel)
        trace.speeds.append(step.speed)
        trace.moving.append(not bench.stationary())
        trace.truncated.append("truncated" in bench.state.flags)
    return trace


@dataclass
class PickPlaceRun:
    """The outcome of one pick-and-place in the point world."""

    state: TaskState
    periods: int
    history: list[Any]
    placements: list[Any]


def pick_and_place(bench: PointBench, obj: PointObject, task: PickPlaceTask,
                   config: PickPlaceConfig | None = None, max_periods: int = 6000) -> PickPlaceRun:
    """Run the task state machine to DONE or FAILED, one control period per step."""
    machine = PickPlaceStateMachine(task, config or PickPlaceConfig())
    for period in range(max_periods):
        pixel, angle = bench.observe(obj)
        tool = bench.tool()
        closed, open_ = jaw_reports(bench.state.gripper)  # what the driver measures, as on a physical arm
        obs = TaskObservation(
            x_e=tool.position, theta_e=tool.yaw, stationary=bench.stationary(), object_pixel=pixel,
            object_angle=angle, gripper_closed=closed, gripper_open=open_,
        )
        command = machine.step(obs, bench.config.ts)
        if machine.state.terminal:
            return PickPlaceRun(machine.state, period + 1, list(machine.history), list(bench.world.placements))
        bench.command(command.pose, command.gripper)
    return PickPlaceRun(machine.state, max_periods, list(machine.history), list(bench.world.placements))

