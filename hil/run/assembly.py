"""`run_bench`: assemble a bench from its files, run the scenario's tasks, tear it all down.

The one place that wires plant (arm and cameras), driver, detector, controller, supervisor,
recorder and clock together, by the names the bench and scenario files give; every exit path
closes them. Anything that stops a run is a `drivers.errors.BenchFault` naming a device and a
cause (a driver, a camera, the supervisor), and the run has one except arm for it: a controlled
stop (an emergency stop when the driver is no longer ACTIVE), an /events ERROR and a closed
recording; the fault is in `RunResult.faults`.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from control.controllers import ControllerSetup, UnknownController, controller_class
from control.vision.calibration import CalibrationError, calibrate_table
from drivers import ArmDriver
from drivers.errors import BenchFault
from hil.run.cameras import gripper_mount
from hil.run.clocks import LockstepClock, RealtimeClock
from hil.run.config import BenchConfig, ScenarioConfig
from hil.run.detector import load_detector
from hil.run.loop import BenchLoop, BenchParts, Injector
from hil.run.plant import plant_class
from hil.run.result import Fault, RunResult
from hil.run.supervisor import Supervisor
from hil.run.tasks import RunError, make_workcell, plan_tasks
from hil.run.telemetry import Telemetry
from recordings import Recorder


def run_bench(bench: BenchConfig, scenario: ScenarioConfig, out: Path, *, seed: int | None = None,
              realtime: bool | None = None, faults: Any = None, inject: Injector | None = None,
              progress: TextIO | None = None) -> RunResult:
    """Assemble the bench, run the scenario's tasks, tear everything down; the run's result.

    An emulated bench starts its emulated arm and renders its cameras from the simulated world; a
    physical one opens `bench.device` and the configured camera sources (a physical bench always
    runs on the wall clock). Ctrl-C stops the arm, closes the recording and re-raises. A camera
    that cannot be opened, an unknown controller or a scene the overhead camera cannot calibrate
    on is bad input (`BenchConfigError`), raised before the arm moves.
    """
    if "gripper" not in bench.driver:
        raise RunError(f"{bench.path}: [driver.gripper]: pick-and-place needs a gripper; add the table "
                       "(see the built-in bench files in hil/configs/)")
    try:
        controller_cls = controller_class(scenario.controller)
    except UnknownController as exc:
        raise RunError(f"{scenario.path}: scenario.controller: {exc}") from None
    seed = scenario.seed if seed is None else seed
    plant_cls = plant_class(bench.kind)
    use_realtime = (bench.clock == "realtime" if realtime is None else realtime) or plant_cls.wall_clock_only
    detector = load_detector(bench, controller_cls, progress or sys.stderr, plant_cls.trains_missing_model)
    cell = make_workcell(scenario, seed)
    names = scenario.tasks or tuple(o.name for o in cell.objects)
    clock: LockstepClock = RealtimeClock(bench.period_s) if use_realtime else LockstepClock(bench.period_s)
    result = RunResult(objects_total=len(names), recording=str(out), controller=scenario.controller, seed=seed,
                       clock=clock.name, min_placed=scenario.min_placed)
    attachments = {"bench.toml": bench.path.read_text(), "scenario.toml": scenario.path.read_text()}
    with contextlib.ExitStack() as stack:
        plant = plant_cls(bench, cell, stack, seed=seed, now=clock.now)  # opens the cameras, not the arm
        run_info = {"clock": clock.name, "seed": seed, "driver": bench.driver.get("driver", ""),
                    "device": plant.device, "bench_kind": bench.kind, "scenario": str(scenario.path),
                    "bench": str(bench.path), "controller": scenario.controller}
        wall0 = time.perf_counter()
        recorder = Recorder(out, run_info=run_info, attachments=attachments)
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
                print(f"\rhil run: {result.objects_placed}/{result.objects_total} placed, "
                      f"sim {clock.now():7.1f} s, {speed:5.1f}x real time", end="", file=progress, flush=True)

        top = max((o.visible_height for o in cell.objects), default=0.035)
        parts = BenchParts(
            plant=plant, driver=driver, controller=controller_cls(_controller_setup(bench, scenario, driver)),
            arm=bench.arm, supervisor=_supervisor(bench, driver),
            telemetry=Telemetry(recorder, clock, driver.joint_names, bench.record_every), clock=clock,
            detector=detector, mount=gripper_mount(bench, controller_cls.travel_height, top),
            gripper_matrix=bench.gripper.matrix, gripper_dist=bench.gripper.dist_coeffs)
        loop = BenchLoop(parts, period_s=bench.period_s, max_periods=scenario.max_periods, inject=inject,
                         progress=show)
        try:
            loop.log("INFO", "bench", f"run start: {len(names)} objects, controller {scenario.controller}, "
                     f"clock {clock.name}, seed {seed}, {bench.kind} bench on {plant.device}")
            clock.start()
            loop.move_to(bench.arm.ready)
            image = plant.overhead.read().image
            parts.telemetry.image("overhead", image)
            try:
                calib = calibrate_table(image, cell.marker_corners(), bench.overhead.matrix,
                                        bench.overhead.dist_coeffs)
            except CalibrationError as exc:
                raise RunError(f"overhead camera: table calibration failed: {exc}") from None
            if loop.overhead_pose is None:
                loop.overhead_pose = calib.world_from_camera
            loop.log("INFO", "calibration", f"overhead camera: {len(calib.marker_ids)} markers, "
                     f"rms {calib.rms_px:.2f} px")
            objects = {o.name: o for o in cell.objects}
            for name, task in plan_tasks(cell, names, detector(image), calib):
                end = loop.pick_and_place(objects[name], task)
                result.object_states[name] = end.state
                result.placements += [j.summary() for j in loop.judge(name, end)]
                show()
            driver.stop()
            loop.log("INFO", "bench", f"run end: {result.objects_placed}/{result.objects_total} placed")
        except BenchFault as exc:
            result.faults.append(Fault(exc.device, exc.cause, clock.periods))
            action = _stop(driver)
            loop.log("ERROR", exc.device, f"{exc.cause}; {action}")
        except KeyboardInterrupt:
            action = _stop(driver)
            result.faults.append(Fault("operator", "interrupted (Ctrl-C)", clock.periods))
            loop.log("ERROR", "operator", f"interrupted (Ctrl-C); {action}")
            raise
        finally:
            result.periods = clock.periods
            result.sim_time_s = clock.now()
            result.clock_stats = clock.stats()
            result.wall_time_s = time.perf_counter() - wall0
            if progress is not None:
                print(file=progress)
    return result


def _controller_setup(bench: BenchConfig, scenario: ScenarioConfig, driver: ArmDriver) -> ControllerSetup:
    """What the controller learns of this bench: the arm model, Ts, and how slow its coarsest joint goes."""
    return ControllerSetup(arm=bench.arm.dh, period_s=bench.period_s, joint_names=driver.joint_names,
                           slowest_joint_speed=max(j.slowest_speed(bench.period_s) for j in driver.joints),
                           lever_arm=bench.arm.lever_arm, reference_pixel=bench.reference_pixel,
                           state_timeout_periods=scenario.state_timeout_periods)


def _supervisor(bench: BenchConfig, driver: ArmDriver) -> Supervisor:
    """The safety supervisor on the driver's joint limits and the bench file's [bench.limits]."""
    joints = driver.joints
    return Supervisor(driver.joint_names, np.array([j.lower for j in joints]), np.array([j.upper for j in joints]),
                      bench.max_joint_step, bench.arm.dh, bench.table_margin, bench.stale_after_s)


def _stop(driver: ArmDriver) -> str:
    """Controlled stop when the driver is still ACTIVE, else an emergency stop; what was done (and why)."""
    try:
        driver.stop()
        return "controlled stop"
    except Exception as exc:  # the driver is in ERROR or the link is gone: cut motion
        driver.emergency_stop()
        return f"emergency stop (controlled stop failed: {exc})"
