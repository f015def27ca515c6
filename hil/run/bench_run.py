"""`hil run`: the bench's main job, Tsai et al.'s pick-and-place, on the emulated (or a physical) bench.

`run_bench` is the one place that assembles the bench (emulator, driver, cameras, detector,
calibration, controller, supervisor, recorder, clock), runs it, and tears it all down on every
exit path. One control period = sense (cameras -> vision), decide (one PickPlaceStateMachine per
object, in task order), supervise (hil/supervisor.py), act (driver.write, driver.read, the
simulated world's period), record (the recordings channel contract), as ../shared/DESIGN.md lays out.
"""

from __future__ import annotations

import bisect
import collections
import contextlib
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np

from control.kinematics import ToolPose, forward, yaw_of
from control.reactive_laws import ReactiveStep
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
from control.vision.calibration import TableCalibration, calibrate_table
from control.vision.classifier import ModelError, ShapeClassifier
from control.vision.latency import reproject_on_plane, rotate_image_angle
from control.vision.pipeline import Detection, ShapeDetector, projection_orientation
from drivers import ArmDriver, JointSpec, JointState, make_driver
from drivers.cameras import Camera, CameraError
from drivers.errors import DriverError
from hil.emulated.arm import emulated_arm
from hil.emulated.point_bench import READY_POSE
from hil.emulated.synthetic_camera import SyntheticCamera
from hil.run.arm_model import ArmModel
from hil.run.cameras import camera_clock, gripper_mount, open_physical_cameras, pinhole_model
from hil.run.config import BenchConfig, ScenarioConfig
from hil.run.config_files import BenchConfigError
from hil.run.supervisor import SafetyStop, Supervisor
from hil.run.trajectory import min_jerk
from recordings import CONTROLLER_GROUPS, Recorder
from sim_backends.emulated_arm import EmulatedArm
from sim_backends.workcell import WorkCell, default_workcell, random_workcell
from sim_backends.workcell.layout import SceneObject, load_workcell
from sim_backends.workcell.render import overhead_camera_pose

_HOLE_KIND = {"sphere": "round", "cube": "square"}
_STATES = list(TaskState)

#: a test hook: called at the start of every period with (period, the emulated arm or None)
Injector = Callable[[int, "EmulatedArm | None"], None]


class RunError(BenchConfigError):
    """The scenario cannot start (an object or hole the overhead camera does not see, say)."""


@dataclass
class Fault:
    """A fault that ended (or marked) the run."""

    device: str
    cause: str
    period: int


class LockstepClock:
    """Simulated time: each period advances it by Ts; nothing waits."""

    name = "lockstep"

    def __init__(self, ts: float) -> None:
        self.ts = ts
        self.periods = 0

    def now(self) -> float:
        """Bench time of the current period [s]."""
        return self.periods * self.ts

    def start(self) -> None:
        """The loop begins now (a no-op in simulated time)."""

    def tick(self) -> None:
        """End of a period."""
        self.periods += 1

    def stats(self) -> dict[str, float]:
        """No jitter in simulated time."""
        return {}


class RealtimeClock(LockstepClock):
    """A fixed period on the wall clock; counts overruns and records each period's start lateness."""

    name = "realtime"

    def __init__(self, ts: float) -> None:
        super().__init__(ts)
        self.t0 = time.perf_counter()
        self.lateness: list[float] = []
        self.overruns = 0

    def start(self) -> None:
        """Period 0 starts now: assembly time (opening devices) is not counted as an overrun."""
        self.t0 = time.perf_counter() - self.periods * self.ts

    def tick(self) -> None:
        """Sleep to the next period boundary (or count an overrun).

        A period that ends more than a whole period late re-anchors the schedule at now: the missed
        periods are skipped, not run back to back, since a burst of commands would overfill a device
        that queues motion (a real-time pulse card refuses the excess with QUEUE_FULL).
        """
        super().tick()
        deadline = self.t0 + self.periods * self.ts
        now = time.perf_counter()
        if now > deadline:
            self.overruns += 1
            if now > deadline + self.ts:
                self.t0 += now - deadline
        else:
            time.sleep(deadline - now)
        self.lateness.append(max(0.0, time.perf_counter() - deadline))

    def stats(self) -> dict[str, float]:
        """Overruns and jitter (start lateness) p50, p99 and max [ms]."""
        late = np.array(self.lateness or [0.0]) * 1e3
        return {"overruns": float(self.overruns), "jitter_p50_ms": float(np.percentile(late, 50)),
                "jitter_p99_ms": float(np.percentile(late, 99)), "jitter_max_ms": float(late.max())}


def load_detector(bench: BenchConfig, err: TextIO) -> ShapeDetector:
    """The Tsai shape model; an emulated bench trains a missing one once, a physical one refuses."""
    from hil.tools.train_shapes import default_model_path, train_shapes

    path = bench.model or default_model_path("tsai")
    try:
        model = ShapeClassifier.load(path, "tsai")
    except ModelError:
        if not bench.emulated:
            raise
        print(f"hil run: no usable shape model at {path}; training one now with `hil train-shapes` "
              "(once, about a minute)", file=err)
        with contextlib.redirect_stdout(err):
            if train_shapes(path, 0, 60, "tsai") != 0:
                raise
        model = ShapeClassifier.load(path, "tsai")
    return ShapeDetector(model, orientation=projection_orientation)


def make_workcell(scenario: ScenarioConfig, seed: int) -> WorkCell:
    """The scenario's work cell."""
    if scenario.workcell == "default":
        return default_workcell()
    if scenario.workcell == "random":
        return random_workcell(seed)
    return load_workcell(scenario.workcell)


def _square_hole_yaw(det: Detection, calib: TableCalibration, z: float) -> float:
    """World yaw [rad] of a square hole's edges from its contour mapped onto the plane at z."""
    world = np.array([calib.pixel_to_world(p, z)[:2] for p in det.contour.reshape(-1, 2).astype(float)])
    (_c, _s, angle) = cv2.minAreaRect((world * 1e4).astype(np.float32))
    a = math.radians(angle)
    return (a + math.pi / 4) % (math.pi / 2) - math.pi / 4


def plan_tasks(cell: WorkCell, names: tuple[str, ...], detections: list[Detection],
               calib: TableCalibration) -> list[tuple[str, PickPlaceTask]]:
    """One PickPlaceTask per named object, from the overhead camera's detections via the calibration."""
    seen = {f"{d.colour}_{d.label}": d for d in detections}
    objects = {o.name: o for o in cell.objects}
    boxes = {b.colour: b for b in cell.boxes}
    out = []
    for name in names:
        obj = objects.get(name)
        if obj is None:
            raise RunError(f"scenario task {name!r}: no such object (objects: {', '.join(objects)})")
        det = seen.get(f"{obj.colour}_{obj.kind}")
        hole_kind = _HOLE_KIND[obj.kind]
        hole = seen.get(f"{obj.colour}_{hole_kind}_hole")
        box = boxes.get(obj.colour)
        if det is None or hole is None or box is None:
            missing = name if det is None else f"the {obj.colour} {hole_kind} hole"
            raise RunError(f"overhead camera: {missing} not found")
        centre = box.round_hole_centre() if hole_kind == "round" else box.square_hole_centre()
        xy = calib.pixel_to_world(np.array(det.centroid), obj.position[2] + obj.visible_height)[:2]
        hxy = calib.pixel_to_world(np.array(hole.centroid), float(centre[2]))[:2]
        theta = _square_hole_yaw(hole, calib, float(centre[2])) if obj.kind == "cube" else None
        out.append((name, PickPlaceTask(obj.kind, (float(xy[0]), float(xy[1])), (float(hxy[0]), float(hxy[1])),
                                        hole_theta=theta)))
    return out


def hardware_floors(config: PickPlaceConfig, joints: tuple[JointSpec, ...], arm: ArmModel,
                    period: float) -> PickPlaceConfig:
    """The task's hardware-aware laws made aware of this arm: each s_min at least the slowest speed
    the arm moves at, `JointSpec.slowest_speed` of its coarsest joint (rad/s for the wrist law f3;
    times the arm's lever arm, m/s, for f1 and f2).

    Table V's s_min is above the stepper card's start rate (0.02 rad/s: 0.011 m/s at the tool), so
    the pulse card runs Table V as printed; a Dynamixel joint moves one count (1.5 mrad) per period
    or not at all (0.077 rad/s at 20 ms), under which f3's 0.025 rad/s never turned the wrist.
    """
    slowest = max(j.slowest_speed(period) for j in joints)
    return dataclasses.replace(config, f1=config.f1.with_speed_floor(slowest * arm.lever_arm),
                               f2=config.f2.with_speed_floor(slowest * arm.lever_arm),
                               f3=config.f3.with_speed_floor(slowest))


@dataclass
class RunResult:
    """The summary of one run (its JSON form is a contract: see `summary`)."""

    objects_total: int
    placements: list[dict[str, Any]] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)
    periods: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    recording: str = ""
    controller: str = "hardware_aware"
    seed: int = 0
    clock: str = "lockstep"
    object_states: dict[str, str] = field(default_factory=dict)
    clock_stats: dict[str, float] = field(default_factory=dict)
    min_placed: int = -1

    @property
    def objects_placed(self) -> int:
        """Objects released into their own hole."""
        return sum(1 for p in self.placements if p["correct"])

    @property
    def success(self) -> bool:
        """No fault and at least `min_placed` (default: every task) objects placed correctly."""
        need = self.objects_total if self.min_placed < 0 else self.min_placed
        return not self.faults and self.objects_placed >= need

    def summary(self) -> dict[str, Any]:
        """The summary JSON (keys objects_total ... recording are a contract)."""
        return {"objects_total": self.objects_total, "objects_placed": self.objects_placed,
                "placements": self.placements, "sim_time_s": round(self.sim_time_s, 6),
                "wall_time_s": round(self.wall_time_s, 3), "periods": self.periods,
                "faults": [{"device": f.device, "cause": f.cause, "period": f.period} for f in self.faults],
                "recording": self.recording, "success": self.success, "controller": self.controller,
                "seed": self.seed, "clock": self.clock, "object_states": self.object_states,
                "speed_vs_real_time": round(self.sim_time_s / self.wall_time_s, 2) if self.wall_time_s > 0 else 0.0,
                **({"clock_stats": self.clock_stats} if self.clock_stats else {})}


class _Bench:
    """The assembled bench, stepped one period at a time."""

    def __init__(self, bench: BenchConfig, scenario: ScenarioConfig, seed: int, emulator: EmulatedArm | None,
                 driver: ArmDriver, recorder: Recorder, clock: LockstepClock, detector: ShapeDetector,
                 result: RunResult, inject: Injector | None, progress: Callable[[], None] | None,
                 cameras: dict[str, Camera] | None = None) -> None:
        self.bench, self.scenario, self.emulator, self.driver = bench, scenario, emulator, driver
        self.recorder, self.clock, self.detector, self.result = recorder, clock, detector, result
        self.inject, self.progress = inject, progress
        self.model = bench.arm
        self.arm = bench.arm.dh
        self.cell = make_workcell(scenario, seed)
        # the simulated world exists only on an emulated bench; a physical one has the real table
        self.world = self.cell.to_point_world() if emulator is not None else None
        self.config = hardware_floors(PickPlaceConfig.table_v(scenario.controller,  # type: ignore[arg-type]
                                                              state_timeout_periods=scenario.state_timeout_periods,
                                                              x_ref=bench.reference_pixel),
                                      driver.joints, bench.arm, bench.period_s)
        top = max((o.visible_height for o in self.cell.objects), default=0.035)
        self.mount = gripper_mount(bench, self.config.z_move, top)
        # emulated: where the renderer puts the camera; physical: solved from the markers at calibration
        self.overhead_pose: np.ndarray | None = (overhead_camera_pose(bench.overhead_height, bench.overhead_above)
                                                 if emulator is not None else None)
        joints = driver.joints
        self.names = driver.joint_names
        self.supervisor = Supervisor(self.names, np.array([j.lower for j in joints]),
                                     np.array([j.upper for j in joints]), bench.max_joint_step, self.arm,
                                     bench.table_margin, bench.stale_after_s)
        self.overhead: Camera
        self.gripper: Camera
        if cameras is None:
            pose = self.overhead_pose
            self.overhead = SyntheticCamera.of_workcell(self.scene, lambda: pose, clock.now,
                                                        pinhole_model(bench.overhead), seed=seed, source="overhead")
            self.gripper = SyntheticCamera.of_workcell(self.scene, self.gripper_pose, clock.now,
                                                       pinhole_model(bench.gripper), seed=seed + 1, source="gripper")
            self.camera_now: Callable[[], float] = clock.now
        else:
            self.overhead, self.gripper = cameras["overhead"], cameras["gripper"]
            self.camera_now = camera_clock
        self.state: JointState = driver.read()
        self.jaw_target = self.state.gripper if self.state.gripper is not None else 0.0
        self.q_cmd = self.state.positions.copy()
        self.joint_history: collections.deque[tuple[float, np.ndarray]] = collections.deque(
            [(self.state.host_time if emulator is None else self.camera_now(), self.state.positions.copy())],
            maxlen=max(8, round(2.0 / bench.period_s)))
        self.obj_name = ""

    # --- the simulated world's view ----------------------------------------------------------
    def scene(self) -> WorkCell:
        """The work cell with the objects where the world has them now."""
        assert self.world is not None
        return self.cell.with_point_world(self.world)

    def true_q(self) -> np.ndarray:
        """The arm's real joint angles [rad]: the emulated motors' positions; on a physical arm the
        best knowledge there is, the measured state."""
        if self.emulator is None:
            return self.state.positions
        return self.emulator.true_joint_angles()

    def true_closure(self) -> float:
        """The jaws' real closure (0 open .. 1 closed): the emulated gripper motor's position."""
        assert self.emulator is not None  # only an emulated bench has a simulated world
        closure = self.emulator.true_gripper_closure()
        assert closure is not None  # run_bench refused a bench without a gripper
        return closure

    def gripper_pose(self) -> np.ndarray:
        """The gripper camera's world pose from FK of the TRUE joint angles."""
        return self.mount.camera_pose(forward(self.arm, self.true_q()))

    # --- one period ----------------------------------------------------------------------------
    def log(self, level: str, source: str, message: str) -> None:
        """An /events entry stamped with the current period."""
        self.recorder.log(self.clock.periods, self.clock.now(), level, source, message)

    def act(self, q_target: np.ndarray, gripper: GripperCommand = "hold") -> None:
        """Supervise, write (joints and gripper), read, advance the world, record, tick the clock."""
        period, t = self.clock.periods, self.clock.now()
        if self.inject is not None:
            self.inject(period, self.emulator)
        q_cmd, _limited = self.supervisor.joints(q_target, self.state.planned)
        self.q_cmd = q_cmd
        closure = gripper_closure(gripper)
        self.driver.write(q_cmd, self.bench.period_s, gripper=closure)
        self.jaw_target = self.jaw_target if closure is None else closure
        self.state = self.driver.read()
        if self.state.faults and self.driver.last_error is not None:
            # a latched device fault is reported by read (the data stays readable); it ends the run
            raise self.driver.last_error
        true = forward(self.arm, self.true_q())
        if self.world is not None:
            self.world.step(true[:3, 3], yaw_of(true), self.true_closure())
        rec = self.recorder
        rec.joint_state("commanded", period, t, self.names, q_cmd)
        rec.joint_state("target", period, t, self.names, q_target)
        rec.joint_state("measured", period, t, self.names, self.state.positions, self.state.velocities)
        rec.internals("gripper", period, t, list(CONTROLLER_GROUPS["gripper"] or ()),
                      [self.jaw_target, math.nan if self.state.gripper is None else self.state.gripper])
        frames = [("world", "tool", true), ("world", "camera_gripper", self.mount.camera_pose(true))]
        if self.overhead_pose is not None:
            frames.append(("world", "camera_overhead", self.overhead_pose))
        rec.transforms(period, t, frames)
        if period % self.bench.record_every == 0:
            rec.image("gripper", period, t, self.gripper.read().image)
            if period % (self.bench.record_every * 10) == 0:
                rec.image("overhead", period, t, self.overhead.read().image)
        self.clock.tick()
        # when the measured state held, on the camera clock (lockstep: the period it is used in)
        self.joint_history.append((self.state.host_time if self.emulator is None else self.camera_now(),
                                   self.state.positions.copy()))
        if self.progress is not None and self.clock.periods % 250 == 0:
            self.progress()
        if self.clock.periods >= self.scenario.max_periods:
            raise SafetyStop("bench/clock", f"scenario.max_periods {self.scenario.max_periods} reached")

    def move_to(self, pose: ToolPose, duration: float = 2.0) -> None:
        """Joint-space minimum-jerk move (the approach to the ready pose)."""
        ik = self.model.solve(pose, self.state.positions)
        if not ik.ok or ik.q is None:
            raise SafetyStop("controller", f"ready pose unreachable: {ik.reason}")
        for q in min_jerk(self.state.positions, ik.q, duration, self.bench.period_s):
            self.act(q)
        for _ in range(10):
            self.act(ik.q)

    def stationary(self) -> bool:
        """At rest: no joint moving and nothing queued in the device (planned == positions)."""
        st = self.state
        return bool(np.all(st.velocities == 0.0) and np.array_equal(st.planned, st.positions))

    def observe(self, obj: SceneObject) -> tuple[np.ndarray | None, float | None]:
        """The object's pixel and cube angle in the gripper camera (same colour and label, nearest
        X_ref), re-expressed at the pose the next command starts from (control/vision/latency.py)."""
        frame = self.gripper.read()
        now = self.camera_now()
        self.supervisor.camera("gripper", frame.stamp, now)
        dets = [d for d in self.detector(frame.image) if d.colour == obj.colour and d.label == obj.kind]
        if not dets:
            return None, None
        x_ref = np.array(self.config.x_ref)
        best = min(dets, key=lambda d: float(np.hypot(*(np.array(d.centroid) - x_ref))))
        pixel, angle = np.array(best.centroid), best.angle
        q_then = self.joints_at(frame.stamp)
        shift = 0.0
        if not np.array_equal(q_then, self.state.planned):  # the arm moved since the exposure
            then, ahead = forward(self.arm, q_then), forward(self.arm, self.state.planned)
            moved = reproject_on_plane(pixel, self.bench.gripper.matrix, self.bench.gripper.dist_coeffs,
                                       self.mount.camera_pose(then), self.mount.camera_pose(ahead),
                                       obj.position[2] + obj.visible_height)
            if moved is not None:
                shift, pixel = float(np.hypot(*(moved - pixel))), moved
            if angle is not None:
                angle = rotate_image_angle(angle, yaw_of(then), yaw_of(ahead))
        self.recorder.internals("gripper_frame", self.clock.periods, self.clock.now(),
                                list(CONTROLLER_GROUPS["gripper_frame"] or ()), [now - frame.stamp, shift])
        return pixel, angle

    def joints_at(self, stamp: float) -> np.ndarray:
        """The measured joints at `stamp` (the camera clock), interpolated in the recent history;
        the oldest or newest entry outside it."""
        history = self.joint_history
        if stamp >= history[-1][0]:
            return history[-1][1]
        if stamp <= history[0][0]:
            return history[0][1]
        stamps = [h[0] for h in history]
        i = bisect.bisect_right(stamps, stamp)
        (t0, q0), (t1, q1) = history[i - 1], history[i]
        w = (stamp - t0) / (t1 - t0) if t1 > t0 else 1.0
        return q0 + w * (q1 - q0)

    def pick_and_place(self, name: str, task: PickPlaceTask) -> TaskState:
        """One object, one state machine, to DONE or FAILED."""
        obj = next(o for o in self.cell.objects if o.name == name)
        self.obj_name = name
        machine = PickPlaceStateMachine(task, self.config)
        self.log("INFO", "task", f"{name}: start ({task.kind} at ({task.object_xy[0]:.3f}, {task.object_xy[1]:.3f}) m "
                 f"to the hole at ({task.hole_xy[0]:.3f}, {task.hole_xy[1]:.3f}) m)")
        while True:
            pixel, angle = (self.observe(obj) if machine.state is TaskState.ALIGN_OBJECT
                            else (None, None))
            # the pose the accepted motion ends at: on a queueing real-time card that is ahead of positions
            tool = self.model.tool(self.state.planned)
            closed, open_ = jaw_reports(self.state.gripper)  # the driver's measured closure, not the world's
            obs = TaskObservation(x_e=tool.position, theta_e=tool.yaw,
                                  stationary=self.stationary(), object_pixel=pixel,
                                  object_angle=angle, gripper_closed=closed, gripper_open=open_)
            command = machine.step(obs, self.bench.period_s)
            if command.transition is not None:
                tr = command.transition
                level = "ERROR" if tr.to_state is TaskState.FAILED else "INFO"
                self.log(level, "task", f"{name}: {tr.from_state.name} -> {tr.to_state.name}: {tr.reason}")
            st = command.internals
            err = st.reactive.position_error_norm if st.reactive is not None else 0.0
            self.recorder.internals("task", self.clock.periods, self.clock.now(),
                                    ["state", "stationary_count", "periods_in_state", "object_seen", "error"],
                                    [_STATES.index(st.state), st.stationary_count, st.periods_in_state,
                                     float(st.object_seen), float(err)])
            if st.reactive is not None:
                self._record_reactive(st.reactive)
            if machine.state.terminal:
                return machine.state
            step = st.reactive
            if step is not None and step.speed == 0.0 and step.angular_velocity == 0.0:
                # Inside every dead band the law commands no motion: hold where the accepted motion
                # ends. Re-solving IK from a quantised pose would not: its pitch is a count off -90
                # deg, the exact solution rounds a count away, and on a coarse arm (Dynamixel: 0.088
                # deg) the joints then alternate between two solutions and never come to rest.
                self.act(self.state.planned, command.gripper)
                continue
            pose = command.pose
            ik = self.model.solve(ToolPose(pose.x, pose.y, pose.z, pose.yaw), self.state.positions)
            if not ik.ok or ik.q is None:
                raise SafetyStop("controller", f"{name} in {machine.state.name}: desired pose ({pose.x:.3f}, "
                                 f"{pose.y:.3f}, {pose.z:.3f}) m unreachable: {ik.reason}")
            self.act(ik.q, command.gripper)

    def judge(self, name: str, task: PickPlaceTask, state: TaskState) -> None:
        """Add the task's placement to the result and to /events.

        Emulated: the simulated world judges where the object really went. Physical: there is no
        ground truth, so the placement is what the controller did: released over the hole of the
        object's colour and shape (`correct` when the task reached DONE), marked `judged_by`.
        """
        result = self.result
        if self.world is not None:
            for p in self.world.placements[len(result.placements):]:
                result.placements.append({"object": p.object, "hole": p.hole, "correct": p.correct,
                                          "judged_by": "world"})
                self.log("INFO" if p.correct else "WARNING", "judge", f"{p.object}: {p.reason}")
            return
        obj = next(o for o in self.cell.objects if o.name == name)
        box = next(b for b in self.cell.boxes if b.colour == obj.colour)
        hole = f"{box.name}_{_HOLE_KIND[obj.kind]}"
        done = state is TaskState.DONE
        result.placements.append({"object": name, "hole": hole, "correct": done, "judged_by": "controller"})
        self.log("INFO" if done else "WARNING", "judge",
                 f"{name}: {'released over' if done else 'not placed in'} {hole} (controller's view; "
                 f"no ground truth on a physical bench)")

    def _record_reactive(self, step: ReactiveStep) -> None:
        """The reactive law's internals on the recording's contract groups (what replay plots)."""
        period, now = self.clock.periods, self.clock.now()
        group = "image_error" if step.mode == "ibvs" else "world_error"
        self.recorder.internals(group, period, now, list(CONTROLLER_GROUPS[group] or ()),
                                [*map(float, step.position_error), step.position_error_norm])
        self.recorder.internals("reactive_velocity", period, now, list(CONTROLLER_GROUPS["reactive_velocity"] or ()),
                                [*map(float, step.velocity), step.angular_velocity])


def _connect_arm(bench: BenchConfig, stack: contextlib.ExitStack, realtime: bool,
                 faults: Any) -> tuple[EmulatedArm | None, ArmDriver]:
    """The arm, ACTIVE, closed by `stack`: the emulated arm behind its real transport, or the bench's device."""
    if bench.emulated:
        return stack.enter_context(emulated_arm(bench.driver, mode="realtime" if realtime else "lockstep",
                                                period_s=bench.period_s, faults=faults))
    driver = stack.enter_context(make_driver(bench.driver, bench.device))
    driver.configure()
    driver.enable()
    return None, driver


def run_bench(bench: BenchConfig, scenario: ScenarioConfig, out: Path, *, seed: int | None = None,
              realtime: bool | None = None, faults: Any = None, inject: Injector | None = None,
              progress: TextIO | None = None) -> RunResult:
    """Assemble the bench, run the scenario's tasks, tear everything down; the run's result.

    An emulated bench starts the emulated card and renders its cameras from the simulated world;
    a physical one opens `bench.device` and the configured camera sources (a physical bench
    always runs on the wall clock). Driver, camera and supervisor faults end the run in a
    controlled stop (an emergency stop when the driver is no longer ACTIVE), a /events ERROR
    naming device and cause, and a closed recording; the fault is in `RunResult.faults`. Ctrl-C
    stops the arm, closes the recording and re-raises. A camera that cannot be opened is bad
    configuration (`BenchConfigError`), raised before the arm is touched.
    """
    if "gripper" not in bench.driver:
        raise RunError(f"{bench.path}: [driver.gripper]: pick-and-place needs a gripper; add the table "
                       "(see hil/configs/pulse_card_5dof.toml)")
    seed = scenario.seed if seed is None else seed
    use_realtime = (bench.clock == "realtime" if realtime is None else realtime) or not bench.emulated
    detector = load_detector(bench, progress or sys.stderr)
    cell = make_workcell(scenario, seed)
    names = scenario.tasks or tuple(o.name for o in cell.objects)
    clock: LockstepClock = RealtimeClock(bench.period_s) if use_realtime else LockstepClock(bench.period_s)
    result = RunResult(objects_total=len(names), recording=str(out), controller=scenario.controller, seed=seed,
                       clock=clock.name, min_placed=scenario.min_placed)
    device = f"emulated {bench.driver.get('driver', 'arm')}" if bench.emulated else bench.device
    run_info = {"clock": clock.name, "seed": seed, "driver": bench.driver.get("driver", ""), "device": device,
                "bench_kind": bench.kind, "scenario": str(scenario.path), "bench": str(bench.path),
                "controller": scenario.controller}
    attachments = {"bench.toml": bench.path.read_text(), "scenario.toml": scenario.path.read_text()}
    with contextlib.ExitStack() as stack:
        cameras = None if bench.emulated else open_physical_cameras(bench, stack)
        camera_names = {str(c.source): c.name for c in (bench.overhead, bench.gripper)}
        wall0 = time.perf_counter()
        recorder = Recorder(out, run_info=run_info, attachments=attachments)
        stack.callback(lambda: recorder.close(result.summary()))
        try:
            emulator, driver = _connect_arm(bench, stack, use_realtime, faults)
        except DriverError as exc:
            result.faults.append(Fault(exc.device, exc.cause, 0))
            recorder.log(0, 0.0, "ERROR", exc.device, f"{exc.cause}; the arm was not started")
            result.wall_time_s = time.perf_counter() - wall0
            return result

        def show() -> None:
            if progress is not None:
                wall = time.perf_counter() - wall0
                speed = clock.now() / wall if wall > 0 else 0.0
                print(f"\rhil run: {result.objects_placed}/{result.objects_total} placed, "
                      f"sim {clock.now():7.1f} s, {speed:5.1f}x real time", end="", file=progress, flush=True)

        b = _Bench(bench, scenario, seed, emulator, driver, recorder, clock, detector, result, inject, show, cameras)
        try:
            b.log("INFO", "bench", f"run start: {len(names)} objects, controller {scenario.controller}, "
                  f"clock {clock.name}, seed {seed}, {bench.kind} bench on {device}")
            clock.start()
            b.move_to(READY_POSE)
            image = b.overhead.read().image
            recorder.image("overhead", clock.periods, clock.now(), image)
            calib = calibrate_table(image, cell.marker_corners(), bench.overhead.matrix, bench.overhead.dist_coeffs)
            if b.overhead_pose is None:
                b.overhead_pose = calib.world_from_camera
            b.log("INFO", "calibration", f"overhead camera: {len(calib.marker_ids)} markers, rms {calib.rms_px:.2f} px")
            for name, task in plan_tasks(cell, names, b.detector(image), calib):
                state = b.pick_and_place(name, task)
                result.object_states[name] = state.name
                b.judge(name, task, state)
                show()
            b.driver.stop()
            b.log("INFO", "bench", f"run end: {result.objects_placed}/{result.objects_total} placed")
        except (DriverError, SafetyStop) as exc:
            result.faults.append(Fault(exc.device, exc.cause, clock.periods))
            action = _stop(b.driver)
            b.log("ERROR", exc.device, f"{exc.cause}; {action}")
        except CameraError as exc:
            cam = f"camera/{camera_names.get(str(exc.source), exc.source)}"
            result.faults.append(Fault(cam, f"{exc.source}: {exc.cause}", clock.periods))
            action = _stop(b.driver)
            b.log("ERROR", cam, f"{exc}; {action}")
        except KeyboardInterrupt:
            action = _stop(b.driver)
            result.faults.append(Fault("operator", "interrupted (Ctrl-C)", clock.periods))
            b.log("ERROR", "operator", f"interrupted (Ctrl-C); {action}")
            raise
        finally:
            result.periods = clock.periods
            result.sim_time_s = clock.now()
            result.clock_stats = clock.stats()
            result.wall_time_s = time.perf_counter() - wall0
            if progress is not None:
                print(file=progress)
    return result


def _stop(driver: Any) -> str:
    """Controlled stop when the driver is still ACTIVE, else an emergency stop; what was done (and why)."""
    try:
        driver.stop()
        return "controlled stop"
    except Exception as exc:  # the driver is in ERROR or the link is gone: cut motion
        driver.emergency_stop()
        return f"emergency stop (controlled stop failed: {exc})"


def run_cli(scenario: Path | None, bench_path: Path | None, out: Path | None, seed: int | None, realtime: bool,
            summary: Path | None) -> int:
    """`hil run`: exit 0 on success, 1 on a fault or unmet success criteria, 2 on bad input."""
    from hil.run.config import load_bench, load_scenario

    bench = load_bench(bench_path)
    sc = load_scenario(scenario)
    if seed is not None and seed < 0:
        raise BenchConfigError(f"--seed must be >= 0, got {seed}")
    out = out or Path("run.mcap")
    if not out.parent.is_dir():
        raise BenchConfigError(f"--out {out}: no such directory {out.parent}")
    try:
        result = run_bench(bench, sc, out, seed=seed, realtime=realtime or None, progress=sys.stderr)
    except ModelError as exc:
        print(f"hil run: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(result.summary(), indent=2)
    if summary is not None:
        summary.write_text(text + "\n")
    print(text)
    for f in result.faults:
        print(f"hil run: stopped at period {f.period}: {f.device}: {f.cause}", file=sys.stderr)
    return 0 if result.success else 1
