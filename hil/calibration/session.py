"""A calibration's bench: the bench file's own plant, driver, supervisor, recorder and clock, no controller.

A calibration moves the arm itself, so it drives the same assembly `hil run` does (hil/run/assembly.py:
the plant of the bench's kind, emulated or physical, the driver from the registry, the safety
supervisor on every command, a recording of it all) through the run loop's joint-space moves, at a
reduced speed. It never touches a transport. Every goal and the joint-space path to it are checked
(`SafetyChecks`) before the first command of the move; a refused one is never commanded.

On a bench that renders its world (an emulated bench) a `twin` bench file may stand in for the truth:
its arm is emulated, its cameras render with its intrinsics, distortion and mount, while the procedure
only knows the bench file under calibration (the rehearsal of a calibration before the real arm).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from control.kinematics import ToolPose
from drivers.cameras import Frame
from drivers.errors import BenchFault
from hil.calibration.hand_eye_poses import MIN_CLEARANCE, SafetyChecks
from hil.run.assembly import bench_supervisor, check_twin, stop_arm
from hil.run.cameras import DEFAULT_OBJECT_TOP, gripper_mount, twin_gripper_mount
from hil.run.clocks import LockstepClock, RealtimeClock
from hil.run.config import BenchConfig
from hil.run.loop import BenchLoop, BenchParts, Injector
from hil.run.plant import Plant, plant_class
from hil.run.telemetry import Telemetry
from recordings import Recorder
from sim_backends.pinhole import GripperCameraMount
from sim_backends.workcell import WorkCell

#: the fraction of every joint's max_velocity a calibration moves at
SPEED_FRACTION = 0.25
#: the shortest move [s]
MIN_MOVE_S = 0.5
#: how long [s] the arm holds still at a view before its frames count (the camera's exposure after the motion)
HOLD_S = 0.2
#: how many periods a calibration may last at most (a bound on a stuck routine, not a budget)
MAX_PERIODS = 10**7


class PoseRefused(RuntimeError):
    """A pose or the path to it failed a safety check; it was not commanded."""


class CalibrationBench:
    """The assembled bench of one calibration (`open_calibration_bench`): move, hold, read frames."""

    def __init__(self, bench: BenchConfig, loop: BenchLoop, plant: Plant, nominal: GripperCameraMount,
                 checks: SafetyChecks, speed: float) -> None:
        self.bench, self.loop, self.plant, self.nominal, self.checks, self.speed = \
            bench, loop, plant, nominal, checks, speed
        self.commanded_min_z = math.inf
        """The lowest tool point [m] over the commands sent (each period's, as the supervisor let it through)."""

    @property
    def joints(self) -> np.ndarray:
        """The measured joints [rad]."""
        return self.loop.state.positions.copy()

    def duration(self, goal: np.ndarray) -> float:
        """The move's duration [s]: every joint's minimum-jerk peak at most `speed` of its max_velocity."""
        vmax = np.array([j.max_velocity for j in self.loop.driver.joints])
        peak = 1.875 * np.abs(np.asarray(goal) - self.loop.state.positions) / (self.speed * vmax)
        return max(MIN_MOVE_S, float(np.max(peak)))

    def move(self, goal: np.ndarray) -> None:
        """Check the goal and the path there, then move there at the reduced speed and settle (`PoseRefused`
        when a check fails: nothing is commanded)."""
        goal = np.asarray(goal, dtype=float)
        problem = self.checks.problem(self.bench.arm, self.nominal, goal) or \
            self.checks.path_problem(self.bench.arm, self.nominal, self.loop.state.positions, goal)
        if problem:
            raise PoseRefused(problem)
        self.loop.move_joints(goal, self.duration(goal))
        self.hold(HOLD_S)

    def move_to(self, pose: ToolPose) -> None:
        """`move` to the IK solution of a tool-down pose nearest the measured joints."""
        ik = self.bench.arm.solve(pose, self.loop.state.positions)
        if not ik.ok or ik.q is None:
            raise PoseRefused(f"({pose.x:.3f}, {pose.y:.3f}, {pose.z:.3f}) m unreachable: {ik.reason}")
        self.move(ik.q)

    def hold(self, seconds: float) -> None:
        """Hold the last command for `seconds`."""
        for _ in range(max(1, round(seconds / self.loop.period_s))):
            self.loop.act(self.loop.q_cmd.copy())

    def frames(self, count: int) -> list[Frame]:
        """`count` gripper-camera frames exposed after the arm settled, one per period (held still)."""
        since = self.plant.camera_now()
        out: list[Frame] = []
        for _ in range(count * 50 + 50):
            frame = self.plant.gripper.read()
            self.loop.supervisor.camera("gripper", frame.stamp, self.plant.camera_now(), frame.image)
            if frame.stamp >= since and (not out or frame.index != out[-1].index):
                out.append(frame)
                if len(out) == count:
                    return out
            self.loop.act(self.loop.q_cmd.copy())
        raise BenchFault("camera/gripper", f"{len(out)} fresh frames of {count} while the arm held still")


def _act_hook(cal: list[CalibrationBench]) -> Injector:
    """A per-period hook that records the lowest tool point commanded (the calibration's safety record)."""
    def hook(_period: int, _plant: Plant) -> None:
        if cal:
            c = cal[0]
            c.commanded_min_z = min(c.commanded_min_z, float(c.bench.arm.tool(c.loop.q_cmd).z))
    return hook


@contextlib.contextmanager
def open_calibration_bench(bench: BenchConfig, cell: WorkCell, recording: Path, procedure: str, *,
                           travel_height: float, twin: BenchConfig | None = None, seed: int = 0,
                           speed: float = SPEED_FRACTION) -> Iterator[CalibrationBench]:
    """The bench assembled for calibration `procedure` on work cell `cell` (what the twin's world holds),
    recording to `recording`; on leaving, the arm stops (a controlled stop, else an emergency stop) and
    everything closes. A camera that cannot be opened is refused before the arm is touched
    (`BenchConfigError`); Ctrl-C stops the arm and re-raises."""
    plant_cls = plant_class(bench.kind)
    check_twin(bench, twin, plant_cls)
    realtime = bench.clock == "realtime" or plant_cls.wall_clock_only
    clock: LockstepClock = RealtimeClock(bench.period_s) if realtime else LockstepClock(bench.period_s)
    nominal = gripper_mount(bench, travel_height, DEFAULT_OBJECT_TOP)
    true_mount = None if twin is None else twin_gripper_mount(twin, travel_height, DEFAULT_OBJECT_TOP)
    with contextlib.ExitStack() as stack:
        plant = plant_cls(twin or bench, cell, stack, seed=seed, now=clock.now)
        run_info = {"clock": clock.name, "seed": seed, "driver": bench.driver.get("driver", ""),
                    "device": plant.device, "bench_kind": bench.kind, "bench": str(bench.path),
                    "job": f"calibrate {procedure}"}
        recorder = Recorder(recording, run_info=run_info, attachments={"bench.toml": bench.path.read_text()})
        stack.callback(recorder.close)
        driver = plant.connect(realtime=realtime)
        joints = driver.joints
        checks = SafetyChecks(np.array([j.lower for j in joints]), np.array([j.upper for j in joints]),
                              max(MIN_CLEARANCE, bench.table_margin))
        telemetry = Telemetry(recorder, clock, driver.joint_names, bench.record_every)
        parts = BenchParts(plant=plant, driver=driver, controller=None, arm=bench.arm,
                           supervisor=bench_supervisor(bench, driver), telemetry=telemetry, clock=clock,
                           mount=nominal, gripper_matrix=bench.gripper.matrix, gripper_dist=bench.gripper.dist_coeffs,
                           tool_from_camera=nominal.camera_pose(np.eye(4)), true_mount=true_mount)
        holder: list[CalibrationBench] = []
        loop = BenchLoop(parts, period_s=bench.period_s, max_periods=MAX_PERIODS, inject=_act_hook(holder))
        cal = CalibrationBench(bench, loop, plant, nominal, checks, speed)
        holder.append(cal)
        loop.log("INFO", "calibration", f"calibrate {procedure} start: {bench.kind} bench on {plant.device}, "
                 f"clock {clock.name}, {speed:.0%} of each joint's max velocity")
        clock.start()
        try:
            yield cal
            driver.stop()
            loop.log("INFO", "calibration", f"calibrate {procedure} end")
        except BenchFault as exc:
            loop.log("ERROR", exc.device, f"{exc.cause}; {stop_arm(driver)}")
            raise
        except KeyboardInterrupt:
            loop.log("ERROR", "operator", f"interrupted (Ctrl-C); {stop_arm(driver)}")
            raise
        except BaseException as exc:
            loop.log("ERROR", "calibration", f"{exc}; {stop_arm(driver)}")
            raise
