"""The pick-and-place job: calibrate the table, plan each object's task, pick and place them.

From the ready pose the overhead camera's image calibrates the table (ArUco markers) and its
detections become one `PickPlaceTask` per object of the scenario's list; the loop then runs each
to its end and the plant judges where the object went.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TextIO

from control.controllers import Controller
from control.vision.calibration import CalibrationError, calibrate_table
from control.vision.pipeline import ShapeDetector
from hil.run.cameras import DEFAULT_OBJECT_TOP, gripper_mount
from hil.run.config import BenchConfig, ScenarioConfig
from hil.run.detector import load_detector
from hil.run.loop import BenchLoop
from hil.run.plant import Plant
from hil.run.result import RunResult
from hil.run.tasks import RunError, plan_tasks
from sim_backends.workcell import WorkCell


class PickPlaceJob:
    """Every named object of the cell into its hole (`[scenario] tasks`; empty: all of them)."""

    needs_gripper = True

    def __init__(self, bench: BenchConfig, scenario: ScenarioConfig, cell: WorkCell, controller: type[Controller],
                 plant: type[Plant], progress: TextIO | None) -> None:
        """Checks that need no arm: a gripper, the shape model (trained on an emulated bench if missing)."""
        if "gripper" not in bench.driver:
            raise RunError(f"{bench.path}: [driver.gripper]: pick-and-place needs a gripper; add the table "
                           "(see the built-in bench files in hil/configs/)")
        self.bench, self.cell = bench, cell
        top = max((o.visible_height for o in cell.objects), default=DEFAULT_OBJECT_TOP)
        self.mount = gripper_mount(bench, controller.travel_height, top)
        self.names = scenario.tasks or tuple(o.name for o in cell.objects)
        self.detector: ShapeDetector = load_detector(bench, controller, progress or sys.stderr,
                                                     plant.trains_missing_model)

    def count_into(self, result: RunResult) -> None:
        """The run's total before it starts: the objects to place."""
        result.objects_total = len(self.names)

    def start_line(self) -> str:
        """The run-start log's count."""
        return f"{len(self.names)} objects"

    def run(self, loop: BenchLoop, result: RunResult, show: Callable[[], None]) -> None:
        """Ready pose, table calibration, then each object's task to its end, judged by the plant."""
        bench, plant = self.bench, loop.plant
        loop.move_to(bench.arm.ready)
        image = plant.overhead.read().image
        loop.telemetry.image("overhead", image)
        try:
            calib = loop.hold_while(lambda: calibrate_table(image, self.cell.marker_corners(), bench.overhead.matrix,
                                                            bench.overhead.dist_coeffs))
        except CalibrationError as exc:
            raise RunError(f"overhead camera: table calibration failed: {exc}") from None
        if loop.overhead_pose is None:
            loop.overhead_pose = calib.world_from_camera
        loop.log("INFO", "calibration", f"overhead camera: {len(calib.marker_ids)} markers, rms {calib.rms_px:.2f} px")
        objects = {o.name: o for o in self.cell.objects}
        plans = loop.hold_while(lambda: plan_tasks(self.cell, self.names, self.detector(image), calib))
        for name, task in plans:
            end = loop.pick_and_place(objects[name], task)
            result.object_states[name] = end.state
            result.placements += [j.summary() for j in loop.judge(name, end)]
            show()

    def progress_line(self, result: RunResult) -> str:
        """The progress line's count."""
        return f"{result.objects_placed}/{result.objects_total} placed"

    def end_line(self, result: RunResult) -> str:
        """The run-end log's outcome."""
        return f"{result.objects_placed}/{result.objects_total} placed"
