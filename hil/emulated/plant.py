"""The emulated plant: the simulated world behind the emulated arm's real transport.

The arm is the bench file's emulated arm (chosen by its driver's name) served on its real
transport, with the driver opened on it exactly as on hardware; the world (`PointWorld`) steps
from the arm's TRUE motor positions and jaw closure; both cameras are rendered from it and stamped
on the bench clock. The world is also the judge of where each released object really went.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from control.kinematics import yaw_of
from drivers import ArmDriver, JointState
from drivers.cameras import LatestFrameCamera
from hil.emulated.arm import emulated_arm
from hil.emulated.camera_faults import FaultyCamera
from hil.emulated.render_process import CameraSpec, RenderProcess
from hil.emulated.synthetic_camera import SyntheticCamera
from hil.run.cameras import pinhole_model
from hil.run.config import BenchConfig
from hil.run.plant import Judgement, Plant
from sim_backends.emulated_arm import EmulatedArm
from sim_backends.workcell import WorkCell
from sim_backends.workcell.render import overhead_camera_pose

REALTIME_FPS = 30.0
"""The frame rate of an emulated camera on the wall clock (a physical camera's, and the twin's)."""


class EmulatedPlant(Plant):
    """The emulated arm, the point world and two synthetic cameras (seeded: `seed`, `seed + 1`)."""

    trains_missing_model = True
    ground_truth = True
    takes_fault_plans = True

    def __init__(self, bench: BenchConfig, cell: WorkCell, stack: contextlib.ExitStack, *, seed: int = 0,
                 now: Callable[[], float] = time.monotonic) -> None:
        super().__init__(bench, cell, stack, seed=seed, now=now)
        self.world = cell.to_point_world()
        self.overhead_pose = overhead_camera_pose(bench.overhead_height, bench.overhead_above)
        self._gripper_pose: Callable[[], np.ndarray] = lambda: np.eye(4)
        pose = self.overhead_pose
        self.render_specs = {"overhead": CameraSpec(pinhole_model(bench.overhead), seed=seed),
                             "gripper": CameraSpec(pinhole_model(bench.gripper), seed=seed + 1)}
        self.camera_poses: dict[str, Callable[[], np.ndarray]] = {"overhead": lambda: pose,
                                                                  "gripper": lambda: self._gripper_pose()}
        keys = {"overhead": self._objects_key, "gripper": self._gripper_key}
        self.synthetic = {name: SyntheticCamera.of_workcell(self.scene, self.camera_poses[name], now, spec.camera,
                                                            spec.params, seed=spec.seed, source=name,
                                                            scene_key=keys[name])
                          for name, spec in self.render_specs.items()}
        self.faulty = {name: FaultyCamera(camera, name, now) for name, camera in self.synthetic.items()}
        self.render_process: RenderProcess | None = None
        """On the wall clock: the child process the cameras render in (./render_process.py)."""
        self.overhead, self.gripper = self.faulty["overhead"], self.faulty["gripper"]
        self.arm: EmulatedArm | None = None
        self._judged = 0

    def connect(self, *, realtime: bool, faults: Any = None) -> ArmDriver:
        """Start the emulated arm behind its transport (lockstep or real time) and open its driver.

        On the wall clock the cameras start first, before the arm is enabled: each is read by its own grabber
        thread at `REALTIME_FPS` (the newest frame, as from a physical camera) and rendered in a child process
        (./render_process.py), so that rendering never delays a control period, not even for the interpreter
        lock. Lockstep renders in the period, when a frame is read."""
        if realtime:  # the cameras first: a child interpreter's start is host silence to an enabled arm's watchdog
            self.render_process = self.stack.enter_context(RenderProcess(self.render_specs))
            for name, synthetic in self.synthetic.items():
                synthetic.renderer = self.render_process.renderer(name, self.scene, self.camera_poses[name])
            for faulty in self.faulty.values():
                faulty.camera = self.stack.enter_context(LatestFrameCamera(faulty.camera, pace_fps=REALTIME_FPS))
                faulty.camera.read()  # its first frame before the loop starts, as a physical camera's
        self.arm, driver = self.stack.enter_context(emulated_arm(
            self.bench.driver, mode="realtime" if realtime else "lockstep", period_s=self.bench.period_s,
            faults=faults))
        self.driver = driver
        return driver

    @property
    def device(self) -> str:
        """"emulated <driver>"."""
        return f"emulated {self.bench.driver.get('driver', 'arm')}"

    def scene(self) -> WorkCell:
        """The work cell with the objects where the world has them now."""
        return self.cell.with_point_world(self.world)

    def _objects_key(self) -> tuple[bytes, ...]:
        """What the overhead camera's frame depends on: where every object is (its pose never changes)."""
        return tuple(o.position.tobytes() + np.float64(o.yaw).tobytes() for o in self.world.objects)

    def _gripper_key(self) -> tuple[bytes, ...]:
        """What the gripper camera's frame depends on: its pose and where every object is."""
        return (np.asarray(self._gripper_pose()).tobytes(), *self._objects_key())

    def set_gripper_camera_pose(self, pose: Callable[[], np.ndarray]) -> None:
        """The gripper camera renders from `pose()` (the loop's FK of the true joints and the mount)."""
        self._gripper_pose = pose

    def camera_now(self) -> float:
        """The bench clock: frames are rendered and stamped in the period they are used in."""
        return self.now()

    def state_time(self, state: JointState) -> float:
        """The bench clock (lockstep: the period the state is used in)."""
        return self.now()

    def true_joints(self, measured: JointState) -> np.ndarray:
        """The emulated motors' positions [rad]."""
        assert self.arm is not None, "connect() first"
        return self.arm.true_joint_angles()

    def advance(self, tool: np.ndarray) -> None:
        """Step the world with the tool where the true joints put it and the jaws as closed as they are."""
        assert self.arm is not None, "connect() first"
        closure = self.arm.true_gripper_closure()
        self.world.step(tool[:3, 3], yaw_of(tool), 0.0 if closure is None else closure)

    def judge(self, name: str, done: bool) -> list[Judgement]:
        """Every release since the last call, as the world saw it (the ground truth)."""
        new = self.world.placements[self._judged:]
        self._judged = len(self.world.placements)
        return [Judgement(p.object, p.hole, p.correct, "world", p.reason) for p in new]

    def inject(self, fault: str, joint: str | None = None) -> None:
        """A device fault of the emulated arm (its `FAULTS`; any other is refused with one line)."""
        assert self.arm is not None, "connect() first"
        self.arm.inject(fault, joint)

    def fault_names(self) -> tuple[str, ...]:
        """The emulated arm's `FAULTS`."""
        assert self.arm is not None, "connect() first"
        return tuple(self.arm.FAULTS)

    def unplug(self) -> None:
        """Take the emulated device away as a pulled cable does."""
        assert self.arm is not None, "connect() first"
        self.arm.unplug()

    def wire_fault(self, kind: str, count: int) -> None:
        """The emulated arm's link loses or corrupts its next `count` frames."""
        assert self.arm is not None, "connect() first"
        self.arm.wire_fault(kind, count)

    def camera_fault(self, camera: str, kind: str, duration_s: float) -> None:
        """The synthetic camera `camera` fails as `kind` for `duration_s` of bench time (0: to the end)."""
        self.faulty[camera].start(kind, duration_s)
