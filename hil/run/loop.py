"""The run loop: one control period = sense, decide, supervise, act, record (../shared/DESIGN.md).

`BenchLoop` drives an assembled bench (`BenchParts`) one object at a time: the controller decides
from the measured joint state and, when it asks, the gripper camera's detections re-expressed at
the pose the next command starts from; a desired tool pose goes through the arm model's IK; the
supervisor bounds every command; the driver moves the arm; the plant advances the world; telemetry
records it all. The loop knows no device, controller or plant kind: each is behind its interface.
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from control.controllers import Controller, ControllerInput, ControllerOutput
from control.kinematics import ToolPose, forward_shared, yaw_of
from control.task import GripperCommand, PickPlaceTask, gripper_closure
from control.vision.latency import reproject_on_plane, rotate_image_angle
from control.vision.pipeline import Detection
from drivers import ArmDriver, JointState
from hil.run.arm_model import ArmModel
from hil.run.clocks import LockstepClock
from hil.run.plant import Judgement, Plant
from hil.run.realtime_priority import lower_this_thread
from hil.run.stage_times import StageTimes
from hil.run.supervisor import SafetyStop, Supervisor
from hil.run.telemetry import Telemetry
from hil.run.trajectory import min_jerk
from hil.run.vision_worker import TargetDetector, VisionWorker
from sim_backends.pinhole import GripperCameraMount
from sim_backends.workcell.layout import SceneObject

T = TypeVar("T")

#: a test and fault hook: called at the start of every period with (period, the plant)
Injector = Callable[[int, Plant], None]

SETTLE_PERIODS = 10
"""Periods `move_to` holds its goal after the trajectory ends, at least."""
ARRIVED_RAD = 0.01
"""How close [rad] every measured joint must be to `move_to`'s goal for the arm to have arrived."""
ARRIVE_TIMEOUT_S = 5.0
"""How long [s] after its trajectory `move_to` waits for the arm to arrive."""


@dataclass
class BenchParts:
    """An assembled bench: everything the loop drives, each behind its interface."""

    plant: Plant
    driver: ArmDriver
    controller: Controller | None
    """What decides each period of a task (None: a routine that only moves the arm, a calibration)."""
    arm: ArmModel
    supervisor: Supervisor
    telemetry: Telemetry
    clock: LockstepClock
    mount: GripperCameraMount
    gripper_matrix: np.ndarray
    gripper_dist: np.ndarray
    tool_from_camera: np.ndarray
    target_detector: TargetDetector | None = None
    """The gripper camera's detector of one object (tracked, hil/run/detector.py); None without vision."""
    vision: VisionWorker | None = None
    """On the real-time clock: the detector in its own thread (hil/run/vision_worker.py); lockstep: None."""
    true_mount: GripperCameraMount | None = None
    """Where the gripper camera really is on the tool when the plant knows it better than the bench file
    (a twin rendered from known truth: a rehearsal of the calibration); None: `mount`."""


class BenchLoop:
    """The assembled bench, stepped one period at a time."""

    def __init__(self, parts: BenchParts, *, period_s: float, max_periods: int, inject: Injector | None = None,
                 progress: Callable[[], None] | None = None) -> None:
        self.parts = parts
        self.plant, self.driver, self.controller, self.arm = parts.plant, parts.driver, parts.controller, parts.arm
        self.supervisor, self.telemetry, self.clock, self.mount = parts.supervisor, parts.telemetry, parts.clock, \
            parts.mount
        self.true_mount = parts.true_mount or parts.mount
        self.period_s, self.max_periods, self.inject, self.progress = period_s, max_periods, inject, progress
        self.cameras = {"overhead": self.plant.overhead, "gripper": self.plant.gripper}
        self.stages = StageTimes()
        self.vision = parts.vision
        self.target_detector = parts.target_detector
        # known when the plant places the camera itself; else solved by the table calibration
        self.overhead_pose: np.ndarray | None = self.plant.overhead_pose
        self._camera_at: tuple[bytes, GripperCameraMount, np.ndarray] | None = None  # see _camera_pose_at
        self.plant.set_gripper_camera_pose(self.gripper_pose)
        self.state: JointState = self.driver.read()
        self.jaw_target = self.state.gripper if self.state.gripper is not None else 0.0
        self.q_cmd = self.state.positions.copy()
        self.joint_history: collections.deque[tuple[float, np.ndarray]] = collections.deque(
            [(self.plant.state_time(self.state), self.state.positions.copy())],
            maxlen=max(8, round(2.0 / period_s)))

    def gripper_pose(self) -> np.ndarray:
        """The gripper camera's world pose from FK of the TRUE joint angles and its true mount."""
        return self._camera_pose_at(forward_shared(self.arm.dh, self.plant.true_joints(self.state))).copy()

    def _camera_pose_at(self, tool: np.ndarray) -> np.ndarray:
        """The true mount's camera pose for a tool pose (read-only), kept for the tool pose it was computed
        at: the period's frames and the renderer's reads until the arm moves ask for the same (from any
        thread)."""
        key, mount, known = tool.tobytes(), self.true_mount, self._camera_at
        if known is None or known[0] != key or known[1] is not mount:
            camera = mount.camera_pose(tool)
            camera.setflags(write=False)
            known = self._camera_at = (key, mount, camera)
        return known[2]

    def log(self, level: str, source: str, message: str) -> None:
        """An /events entry stamped with the current period."""
        self.telemetry.log(level, source, message)

    # --- one period ----------------------------------------------------------------------------
    def act(self, q_target: np.ndarray, gripper: GripperCommand = "hold") -> None:
        """Record the period's camera images (the scene the controller saw), supervise, write (joints and
        gripper), read, advance the world, record, tick the clock."""
        stages, now = self.stages, time.perf_counter
        if self.inject is not None:
            self.inject(self.clock.periods, self.plant)
        for camera in self.telemetry.images_due():
            t0 = now()
            image = self.cameras[camera].read().image
            t1 = now()
            self.telemetry.image(camera, image)
            stages.add("render", t1 - t0)
            stages.add("recording", now() - t1)
        t0 = now()
        q_cmd, _limited = self.supervisor.joints(q_target, self.state.planned)
        self.q_cmd = q_cmd
        closure = gripper_closure(gripper)
        t1 = now()
        self.driver.write(q_cmd, self.period_s, gripper=closure)
        self.jaw_target = self.jaw_target if closure is None else closure
        self.state = self.driver.read()
        t2 = now()
        stages.add("control", t1 - t0)
        stages.add("driver", t2 - t1)
        for line in self.driver.take_link_events():
            self.log("WARNING", self.driver.device, line)
        if self.state.faults and self.driver.last_error is not None:
            # a latched device fault is reported by read (the data stays readable); it ends the run
            raise self.driver.last_error
        true = forward_shared(self.arm.dh, self.plant.true_joints(self.state))  # read-only: only read below
        self.plant.advance(true)
        t3 = now()
        frames = [("world", "tool", true), ("world", "camera_gripper", self._camera_pose_at(true))]
        if self.overhead_pose is not None:
            frames.append(("world", "camera_overhead", self.overhead_pose))
        self.telemetry.period(q_target, q_cmd, self.state, self.jaw_target, frames)
        stages.add("plant", t3 - t2)
        stages.add("recording", now() - t3)
        self.clock.tick()
        # when the measured state held, on the camera clock (lockstep: the period it is used in)
        self.joint_history.append((self.plant.state_time(self.state), self.state.positions.copy()))
        if self.progress is not None and self.clock.periods % 250 == 0:
            self.progress()
        if self.clock.periods >= self.max_periods:
            raise SafetyStop("bench/clock", f"scenario.max_periods {self.max_periods} reached")

    def move_to(self, pose: ToolPose, duration: float = 2.0, near: np.ndarray | None = None) -> None:
        """Joint-space minimum-jerk move (the approach to the ready pose); the IK solution nearest
        `near` (default: where the arm is), then as `move_joints`."""
        ik = self.arm.solve(pose, self.state.positions if near is None else near)
        if not ik.ok or ik.q is None:
            raise SafetyStop("controller", f"ready pose unreachable: {ik.reason}")
        self.move_joints(ik.q, duration)

    def move_joints(self, goal: np.ndarray, duration: float = 2.0) -> None:
        """Joint-space minimum-jerk move to `goal` [rad] over `duration` [s]. It holds the goal for
        `SETTLE_PERIODS`, and longer (up to `duration` more) until the measured joints are within
        `ARRIVED_RAD` of it: an arm slowed on the way (late periods of a lossy link) still starts its task
        from the pose it was sent to; one that has not arrived `ARRIVE_TIMEOUT_S` after the trajectory ended
        is a SafetyStop."""
        goal = np.asarray(goal, dtype=float)
        for q in min_jerk(self.state.positions, goal, duration, self.period_s):
            self.act(q)
        for _ in range(SETTLE_PERIODS):
            self.act(goal)
        for _ in range(round(ARRIVE_TIMEOUT_S / self.period_s)):
            if np.max(np.abs(self.state.positions - goal)) <= ARRIVED_RAD:
                return
            self.act(goal)
        off = float(np.max(np.abs(self.state.positions - goal)))
        raise SafetyStop("controller", f"pose not reached: a joint {np.degrees(off):.2f} deg off "
                         f"{ARRIVE_TIMEOUT_S:.0f} s after the move ended")

    def hold_while(self, work: Callable[[], T]) -> T:
        """`work()` (a table calibration, a task plan: tens of ms of vision) while the arm holds where it was
        sent. On the wall clock it runs in a thread and the loop keeps commanding the hold every period, so
        that it never delays one; lockstep runs it between two periods, as before (the same run)."""
        if not self.clock.wall_clock:
            return work()
        done: list[T] = []
        failed: list[BaseException] = []

        def run() -> None:
            lower_this_thread()  # vision work, not the control thread's: the normal scheduler
            try:
                done.append(work())
            except BaseException as exc:  # handed to the loop's thread
                failed.append(exc)

        worker = threading.Thread(target=run, name="hold-while", daemon=True)
        worker.start()
        hold = self.q_cmd.copy()
        while worker.is_alive():
            self.act(hold)
        worker.join()
        if failed:
            raise failed[0]
        return done[0]

    # --- sensing -------------------------------------------------------------------------------
    def observe(self, obj: SceneObject) -> tuple[Detection, ...]:
        """The gripper camera's detections of `obj` (same colour and label), each re-expressed at the
        pose the next command starts from (control/vision/latency.py). In the period (lockstep), or the
        newest measurement of the vision worker (real time: nothing before its first)."""
        if self.vision is not None:
            self.vision.want((obj.colour, obj.kind))
            measured = self.vision.latest()
            if measured is None:
                return ()
            frame, dets = measured.frame, list(measured.detections)
            now = self.plant.camera_now()
            self.supervisor.camera("gripper", frame.stamp, now, frame.image)
        else:
            t0 = time.perf_counter()
            frame = self.plant.gripper.read()
            t1 = time.perf_counter()
            now = self.plant.camera_now()
            self.supervisor.camera("gripper", frame.stamp, now, frame.image)
            assert self.target_detector is not None, "a pick-and-place bench has a gripper camera detector"
            dets = self.target_detector.detect(frame.image, obj.colour, obj.kind)
            self.stages.add("render", t1 - t0)
            self.stages.add("vision", time.perf_counter() - t1)
        if not dets:
            return ()
        moved = [self._reexpress(d, frame.stamp, obj.position[2] + obj.visible_height) for d in dets]
        self.telemetry.gripper_frame(now - frame.stamp, max(shift for _d, shift in moved))
        return tuple(d for d, _shift in moved)

    def _reexpress(self, det: Detection, stamp: float, plane_z: float) -> tuple[Detection, float]:
        """`det` as seen from where the accepted motion ends, and how far [px] its centroid moved."""
        pixel, angle = np.array(det.centroid), det.angle
        q_then = self.joints_at(stamp)
        shift = 0.0
        if np.array_equal(q_then, self.state.planned):  # the arm has not moved since the exposure
            return det, shift
        then, ahead = forward_shared(self.arm.dh, q_then), forward_shared(self.arm.dh, self.state.planned)
        moved = reproject_on_plane(pixel, self.parts.gripper_matrix, self.parts.gripper_dist,
                                   self.mount.camera_pose(then), self.mount.camera_pose(ahead), plane_z)
        if moved is not None:
            shift, pixel = float(np.hypot(*(moved - pixel))), moved
        if angle is not None:
            angle = rotate_image_angle(angle, yaw_of(then), yaw_of(ahead))
        return dataclasses.replace(det, centroid=(float(pixel[0]), float(pixel[1])), angle=angle), shift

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

    # --- one object ----------------------------------------------------------------------------
    def pick_and_place(self, obj: SceneObject, task: PickPlaceTask) -> ControllerOutput:
        """One object, one task of the controller, to its end (done or failed); the last output."""
        name = obj.name
        assert self.controller is not None, "a pick-and-place bench has a controller"
        self.controller.begin(task)
        if self.vision is not None:
            self.vision.want(None)  # a new object: the worker drops its track when it is next asked
        elif self.target_detector is not None:
            self.target_detector.reset()  # a new object: no track yet
        self.log("INFO", "task", f"{name}: start ({task.kind} at ({task.object_xy[0]:.3f}, {task.object_xy[1]:.3f}) m "
                 f"to the hole at ({task.hole_xy[0]:.3f}, {task.hole_xy[1]:.3f}) m)")
        while True:
            st = self.state
            wants_view = self.controller.wants_view()
            detections = self.observe(obj) if wants_view else None
            if not wants_view and self.vision is not None:
                self.vision.want(None)
            t0 = time.perf_counter()
            out = self.controller.step(ControllerInput(self.clock.periods, self.clock.now(), self.period_s,
                                                       st.positions, st.velocities, st.planned, st.gripper,
                                                       detections))
            self.stages.add("control", time.perf_counter() - t0)
            for event in out.events:
                self.log(event.level, "task", f"{name}: {event.message}")
            t0 = time.perf_counter()
            self.telemetry.internals(out.internals)
            self.stages.add("recording", time.perf_counter() - t0)
            if out.status != "running":
                return out
            if out.joints is not None:
                self.act(out.joints, out.gripper)
                continue
            pose = out.pose
            assert pose is not None
            t0 = time.perf_counter()
            ik = self.arm.solve(pose, self.state.positions)
            self.stages.add("control", time.perf_counter() - t0)
            if not ik.ok or ik.q is None:
                raise SafetyStop("controller", f"{name} in {out.state}: desired pose ({pose.x:.3f}, "
                                 f"{pose.y:.3f}, {pose.z:.3f}) m unreachable: {ik.reason}")
            self.act(ik.q, out.gripper)

    def judge(self, name: str, out: ControllerOutput) -> list[Judgement]:
        """Where the object went, by the plant's judge; each also to /events."""
        judged = self.plant.judge(name, out.status == "done")
        for j in judged:
            self.log("INFO" if j.correct else "WARNING", "judge", f"{j.object}: {j.reason}")
        return judged
