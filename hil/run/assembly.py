"""`run_bench`: assemble a bench from its files, run the scenario's job, tear it all down.

The one place that wires plant (arm and cameras), driver, detector, controller, supervisor,
recorder and clock together, by the names the bench and scenario files give; every exit path
closes them. Anything that stops a run is a `drivers.errors.BenchFault` naming a device and a
cause (a driver, a camera, the supervisor), and the run has one except arm for it: a controlled
stop (an emergency stop when the driver is no longer ACTIVE), an /events ERROR and a closed
recording; the fault is in `RunResult.faults`.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from control.controllers import ControllerSetup, UnknownController, controller_class
from drivers import ArmDriver
from drivers.errors import BenchFault
from hil.run.cameras import DEFAULT_OBJECT_TOP, twin_gripper_mount
from hil.run.clocks import LockstepClock, RealtimeClock
from hil.run.config import BenchConfig, ScenarioConfig
from hil.run.control_cpu import control_cpu_pinned
from hil.run.cpu_wakeup import cpu_wakeup_held
from hil.run.detector import target_detector
from hil.run.fault_plan import CAMERA_FAULTS, UNPLUG, WIRE_FAULTS, FaultAt, FaultPlan
from hil.run.jobs import job_class
from hil.run.loop import BenchLoop, BenchParts, Injector
from hil.run.plant import Plant, plant_class
from hil.run.realtime_priority import (
    REALTIME_SWITCH_INTERVAL_S,
    lower_worker_threads,
    raise_control_thread,
    realtime_priority,
    switch_interval,
)
from hil.run.result import Fault, RunResult
from hil.run.supervisor import Supervisor
from hil.run.tasks import RunError, make_workcell
from hil.run.telemetry import Telemetry
from hil.run.vision_worker import VisionWorker
from recordings import Recorder
from sim_backends.pinhole import GripperCameraMount
from sim_backends.workcell import WorkCell

LOCKSTEP_RECORDING_WAIT_S = 30.0
"""How long [s] a lockstep period waits for room in the recorder's queue before a message is lost: lockstep
has no deadline, so a writer slowed by a loaded machine slows the run instead (the wall clock never waits)."""


def run_bench(bench: BenchConfig, scenario: ScenarioConfig, out: Path, *, seed: int | None = None,
              realtime: bool | None = None, faults: Any = None, inject: Injector | None = None,
              progress: TextIO | None = None, plan: FaultPlan | None = None,
              twin: BenchConfig | None = None) -> RunResult:
    """Assemble the bench, run the scenario's tasks, tear everything down; the run's result.

    An emulated bench starts its emulated arm and renders its cameras from the simulated world; a
    physical one opens `bench.device` and the configured camera sources (a physical bench always
    runs on the wall clock). Ctrl-C stops the arm, closes the recording and re-raises. A camera
    that cannot be opened, an unknown controller or a scene the overhead camera cannot calibrate
    on is bad input (`BenchConfigError`), raised before the arm moves.

    `plan` (default: the scenario's [faults]) is what goes wrong, applied by the emulated arm and the
    plant (hil/run/fault_plan.py); a fault the arm cannot produce is refused before the arm moves.
    `faults` (an arm's own wire-fault object) and `inject` (a per-period hook) are the test hooks.

    `twin` (a plant that renders its world only: an emulated bench) is the bench file the world is built
    from instead of `bench`: its arm, its cameras' intrinsics and distortion, its gripper camera's mount,
    the known truth a calibrated `bench` is rehearsed against.
    """
    try:
        controller_cls = controller_class(scenario.controller)
    except UnknownController as exc:
        raise RunError(f"{scenario.path}: scenario.controller: {exc}") from None
    seed = scenario.seed if seed is None else seed
    plan = plan if plan is not None else scenario.faults
    if plan is not None and faults is None:
        faults = plan.wire(seed)
    plant_cls = plant_class(bench.kind)
    check_twin(bench, twin, plant_cls)
    if plan is not None and not plant_cls.takes_fault_plans:
        raise RunError(f"{bench.path}: a {bench.kind} bench takes no fault plan ({plan.source})")
    use_realtime = (bench.clock == "realtime" if realtime is None else realtime) or plant_cls.wall_clock_only
    cell = make_workcell(scenario, seed)
    job = job_class(scenario.job)(bench, scenario, cell, controller_cls, plant_cls, progress)
    clock: LockstepClock = RealtimeClock(bench.period_s) if use_realtime else LockstepClock(bench.period_s)
    result = RunResult(objects_total=0, recording=str(out), controller=scenario.controller, seed=seed,
                       clock=clock.name, min_placed=scenario.min_placed, job=scenario.job)
    job.count_into(result)
    attachments = {"bench.toml": bench.path.read_text(), "scenario.toml": scenario.path.read_text()}
    with contextlib.ExitStack() as stack:
        got: list[str] = []  # what the OS granted the run (priority, CPU wake-up, control CPU), for its start line
        if use_realtime:  # before any thread starts: they all inherit it
            got.append(stack.enter_context(realtime_priority()))
            stack.enter_context(switch_interval(REALTIME_SWITCH_INTERVAL_S))
        if bench.hold_cpu_wakeup:  # every pty hop and period boundary wakes a CPU: keep them from halting
            got.append(stack.enter_context(cpu_wakeup_held()))
        plant = plant_cls(twin or bench, cell, stack, seed=seed, now=clock.now)  # opens the cameras, not the arm
        run_info = {"clock": clock.name, "seed": seed, "driver": bench.driver.get("driver", ""),
                    "device": plant.device, "bench_kind": bench.kind, "scenario": str(scenario.path),
                    "bench": str(bench.path), "controller": scenario.controller, "job": scenario.job}
        wall0 = time.perf_counter()
        recorder = Recorder(out, run_info=run_info, attachments=attachments,
                            full_wait_s=None if use_realtime else LOCKSTEP_RECORDING_WAIT_S)
        stack.callback(lambda: recorder.close(result.summary()))
        try:
            driver = plant.connect(realtime=use_realtime, faults=faults)
        except BenchFault as exc:
            result.faults.append(Fault(exc.device, exc.cause, 0))
            recorder.log(0, 0.0, "ERROR", exc.device, f"{exc.cause}; the arm was not started")
            result.wall_time_s = time.perf_counter() - wall0
            return result

        def show() -> None:
            if progress is not None:
                wall = time.perf_counter() - wall0
                speed = clock.now() / wall if wall > 0 else 0.0
                print(f"\rhil run: {job.progress_line(result)}, "
                      f"sim {clock.now():7.1f} s, {speed:5.1f}x real time", end="", file=progress, flush=True)

        hand_eye = job.mount.camera_pose(np.eye(4))
        try:
            controller = controller_cls(_controller_setup(bench, scenario, driver, hand_eye))
        except ValueError as exc:  # e.g. a model file that does not fit this arm: before the arm moves
            raise RunError(f"{scenario.path}: [controller]: {exc}") from None
        detector = getattr(job, "detector", None)
        tracked = None if detector is None else target_detector(detector, bench.reference_pixel)
        vision = None
        if use_realtime and tracked is not None:
            # a detection never delays a period on the wall clock; lockstep keeps it in the period
            vision = stack.enter_context(contextlib.closing(VisionWorker(plant.gripper, tracked).start()))
        parts = BenchParts(
            plant=plant, driver=driver, controller=controller, arm=bench.arm,
            supervisor=bench_supervisor(bench, driver),
            telemetry=Telemetry(recorder, clock, driver.joint_names, bench.record_every), clock=clock,
            mount=job.mount, gripper_matrix=bench.gripper.matrix,
            gripper_dist=bench.gripper.dist_coeffs, tool_from_camera=hand_eye, target_detector=tracked,
            vision=vision, true_mount=None if twin is None else twin_mount(twin, controller_cls.travel_height, cell))
        if plan is not None:
            plan.check(plant.fault_names(), driver.joint_names)
        loop = BenchLoop(parts, period_s=bench.period_s, max_periods=scenario.max_periods,
                         inject=_injector(plan, inject, parts.telemetry, bench.period_s), progress=show)
        if bench.pin_control_cpu and not use_realtime:  # once every worker runs: they go to the other CPUs
            got.append(stack.enter_context(control_cpu_pinned()))
        granted = f" ({', '.join(got)})" if got else ""
        try:
            loop.log("INFO", "bench", f"run start: {job.start_line()}, controller {scenario.controller}, "
                     f"clock {clock.name}{granted}, seed {seed}, {bench.kind} bench on {plant.device}")
            if use_realtime:
                raise_control_thread()
                lower_worker_threads()
            clock.start()
            job.run(loop, result, show)
            driver.stop()
            loop.log("INFO", "bench", f"run end: {job.end_line(result)}")
        except BenchFault as exc:
            result.faults.append(Fault(exc.device, exc.cause, clock.periods))
            action = stop_arm(driver)
            loop.log("ERROR", exc.device, f"{exc.cause}; {action}")
        except KeyboardInterrupt:
            action = stop_arm(driver)
            result.faults.append(Fault("operator", "interrupted (Ctrl-C)", clock.periods))
            loop.log("ERROR", "operator", f"interrupted (Ctrl-C); {action}")
            raise
        finally:
            result.periods = clock.periods
            result.sim_time_s = clock.now()
            result.clock_stats = clock.stats()
            result.link = driver.link_stats()
            if result.link.get("retries") or result.link.get("late_periods"):
                loop.log("WARNING" if result.link.get("late_periods") else "INFO", driver.device,
                         f"link: {result.link['retries']} retries, {result.link['late_periods']} late periods "
                         f"(longest streak {result.link['longest_late_streak']})")
            result.wall_time_s = time.perf_counter() - wall0
            result.stage_seconds = loop.stages.summary(result.wall_time_s)
            if progress is not None:
                print(file=progress)
    return result


def _injector(plan: FaultPlan | None, inject: Injector | None, telemetry: Telemetry,
              period_s: float) -> Injector | None:
    """The loop's per-period hook: the plan's faults at their periods (each logged to /events), then `inject`."""
    if plan is None or not plan.at:
        return inject
    extra = inject

    def apply(plant: Plant, f: FaultAt) -> None:
        where = f" on {f.joint}" if f.joint else (f" on the {f.camera} camera" if f.camera else "")
        where += f" ({f.count} frames)" if f.fault in WIRE_FAULTS else ""
        telemetry.log("WARNING", "faults", f"fault injected: {f.fault}{where} (plan, period {f.period})")
        if f.fault == UNPLUG:
            plant.unplug()
        elif f.fault in WIRE_FAULTS:
            plant.wire_fault(f.fault, f.count)
        elif f.fault in CAMERA_FAULTS:
            assert f.camera is not None
            plant.camera_fault(f.camera, f.fault, f.periods * period_s)
        else:
            plant.inject(f.fault, f.joint)

    pending = list(plan.at)

    def hook(period: int, plant: Plant) -> None:
        while pending and pending[0].period <= period:
            apply(plant, pending.pop(0))
        if extra is not None:
            extra(period, plant)

    return hook


def _controller_setup(bench: BenchConfig, scenario: ScenarioConfig, driver: ArmDriver,
                      tool_from_camera: np.ndarray) -> ControllerSetup:
    """What the controller learns of this bench: the arm model, Ts, how slow its coarsest joint goes,
    the gripper camera (intrinsics and hand-eye transform) and the scenario's [controller] options."""
    return ControllerSetup(arm=bench.arm.dh, period_s=bench.period_s, joint_names=driver.joint_names,
                           slowest_joint_speed=max(j.slowest_speed(bench.period_s) for j in driver.joints),
                           lever_arm=bench.arm.lever_arm, reference_pixel=bench.reference_pixel,
                           state_timeout_periods=scenario.state_timeout_periods, options=scenario.controller_options,
                           camera_matrix=bench.gripper.matrix, tool_from_camera=tool_from_camera)


def check_twin(bench: BenchConfig, twin: BenchConfig | None, plant_cls: type[Plant]) -> None:
    """Refuse (`RunError`, one line) a twin the bench cannot be rehearsed on: a plant that does not render its
    world, another driver or other joints."""
    if twin is None:
        return
    if not plant_cls.ground_truth:
        raise RunError(f"{bench.path}: a {bench.kind} bench has no twin (only a bench that renders its world does)")
    if twin.driver.get("driver") != bench.driver.get("driver") or twin.arm.joint_names != bench.arm.joint_names:
        raise RunError(f"{twin.path}: the twin's driver {twin.driver.get('driver')!r} and joints "
                       f"{', '.join(twin.arm.joint_names)} are not the bench's ({bench.driver.get('driver')!r}, "
                       f"{', '.join(bench.arm.joint_names)})")


def twin_mount(twin: BenchConfig, travel_height: float, cell: WorkCell) -> GripperCameraMount:
    """Where a twin's gripper camera really is on the tool, as a job places it (`gripper_mount`)."""
    top = max((o.visible_height for o in cell.objects), default=DEFAULT_OBJECT_TOP)
    return twin_gripper_mount(twin, travel_height, top)


def bench_supervisor(bench: BenchConfig, driver: ArmDriver) -> Supervisor:
    """The safety supervisor on the driver's joint limits and the bench file's [bench.limits]."""
    joints = driver.joints
    return Supervisor(driver.joint_names, np.array([j.lower for j in joints]), np.array([j.upper for j in joints]),
                      bench.max_joint_step, bench.arm.dh, bench.table_margin, bench.stale_after_s)


def stop_arm(driver: ArmDriver) -> str:
    """Controlled stop when the driver is still ACTIVE, else an emergency stop; what was done (and why)."""
    try:
        driver.stop()
        return "controlled stop"
    except Exception as exc:  # the driver is in ERROR or the link is gone: cut motion
        driver.emergency_stop()
        return f"emergency stop (controlled stop failed: {exc})"
