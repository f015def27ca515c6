"""The scenario's work cell and its tasks: which object goes to which hole, seen by the overhead camera."""

from __future__ import annotations

import math

import cv2
import numpy as np

from control.task import PickPlaceTask
from control.vision.calibration import TableCalibration
from control.vision.pipeline import Detection
from hil.run.config import ScenarioConfig
from hil.run.config_files import BenchConfigError
from sim_backends.workcell import WorkCell, default_workcell, random_task_cell
from sim_backends.workcell.layout import load_workcell, pan_workcell

#: an object's kind -> the shape of its hole
HOLE_KIND = {"sphere": "round", "cube": "square"}


class RunError(BenchConfigError):
    """The scenario cannot start (an object or hole the overhead camera does not see, say)."""


def make_workcell(scenario: ScenarioConfig, seed: int) -> WorkCell:
    """The scenario's work cell."""
    if scenario.workcell == "default":
        return default_workcell()
    if scenario.workcell == "random":
        return random_task_cell(seed)
    if scenario.workcell in ("pan", "pan_interference"):
        return pan_workcell(interference=scenario.workcell == "pan_interference")
    return load_workcell(scenario.workcell)


def hole_of(cell: WorkCell, name: str) -> str:
    """The name of the hole object `name` belongs in: the box of its colour, the hole of its shape."""
    obj = next(o for o in cell.objects if o.name == name)
    box = next(b for b in cell.boxes if b.colour == obj.colour)
    return f"{box.name}_{HOLE_KIND[obj.kind]}"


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
        hole_kind = HOLE_KIND[obj.kind]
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
