"""The reference pixel (Tsai et al.'s Table V X_ref): where an object centred between the open jaws appears
in the gripper camera with the tool at the travel height Z_move.

The arm goes to the ready pose's x, y and yaw at Z_move (checked and supervised as every calibration
move, hil/calibration/session.py) with its jaws open; the object is under the jaws (on a physical
bench the operator centres it; the twin places a sphere there); the bench's own shape detector (the
controller's, hil/run/detector.py) finds it in a few gripper frames, and the median of its centroids
is the reference pixel. On a twin the truth is the projection of the object through the twin's mount
and intrinsics (sim_backends/workcell/render.py project_centroids).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from control.controllers import controller_class
from control.kinematics import ToolPose
from control.vision.pipeline import Detection
from hil.calibration.session import HOLD_S, SPEED_FRACTION, open_calibration_bench
from hil.run.cameras import pinhole_model
from hil.run.config import BenchConfig
from hil.run.config_files import BenchConfigError
from hil.run.detector import load_detector
from hil.run.plant import plant_class
from sim_backends.workcell import SceneObject, WorkCell
from sim_backends.workcell.render import project_centroids

#: the gripper frames whose centroids' median is the reference pixel
FRAMES = 5
#: the object the twin centres under the jaws (a sphere: its silhouette is what the detector sees, from any side)
TWIN_OBJECT = SceneObject("red_sphere", "sphere", "red", (0.0, 0.0, 0.0), 0.035)
#: the labels of graspable objects (not holes) the detector gives
OBJECT_LABELS = ("sphere", "cube")


class ObjectNotSeen(BenchConfigError):
    """No object under the jaws in the gripper camera's frames (bad input: nothing there to find)."""


@dataclass(frozen=True)
class ReferencePixel:
    """The reference pixel found [px], its spread over the frames [px], the object seen, and on a twin the
    truth [px] (None on a physical bench)."""

    pixel: tuple[float, float]
    spread_px: float
    label: str
    truth: tuple[float, float] | None = None

    @property
    def error_px(self) -> float | None:
        """Distance [px] from the truth (a twin only)."""
        if self.truth is None:
            return None
        return float(math.hypot(self.pixel[0] - self.truth[0], self.pixel[1] - self.truth[1]))


def _nearest(detections: list[Detection], prior: tuple[float, float]) -> Detection | None:
    """The object detection nearest the `prior` pixel (holes and other labels left out)."""
    objects = [d for d in detections if d.label in OBJECT_LABELS]
    if not objects:
        return None
    return min(objects, key=lambda d: math.hypot(d.centroid[0] - prior[0], d.centroid[1] - prior[1]))


def reference_cell(bench: BenchConfig) -> WorkCell:
    """The twin's table for the reference pixel: `TWIN_OBJECT` centred under the ready pose, nothing else."""
    ready = bench.arm.ready
    return WorkCell(objects=(SceneObject(TWIN_OBJECT.name, TWIN_OBJECT.kind, TWIN_OBJECT.colour,
                                         (ready.x, ready.y, 0.0), TWIN_OBJECT.size),))


def run_reference_pixel(bench: BenchConfig, recording: Path, *, controller: str, twin: BenchConfig | None = None,
                        speed: float = SPEED_FRACTION, in_place: Callable[[], None] = lambda: None) -> ReferencePixel:
    """Find the reference pixel of `bench` with `controller`'s travel height and shape detector (on a twin,
    a sphere centred under the jaws at the ready pose's x, y). `in_place()` is called once the arm holds at
    Z_move with its jaws open (the operator centres the object then; the arm keeps holding on the wall
    clock meanwhile). `ObjectNotSeen` when no frame shows an object."""
    cls = controller_class(controller)
    ready = bench.arm.ready
    pose = ToolPose(ready.x, ready.y, float(cls.travel_height), ready.yaw)
    cell = reference_cell(bench)
    obj = cell.objects[0]
    detector = load_detector(bench, cls, sys.stderr, plant_class(bench.kind).trains_missing_model)
    found: list[Detection] = []
    truth = None
    with open_calibration_bench(bench, cell, recording, "reference-pixel", travel_height=cls.travel_height,
                                twin=twin, speed=speed) as cal:
        cal.move_to(pose)
        if "gripper" in bench.driver:
            cal.loop.act(cal.loop.q_cmd.copy(), "open")
            cal.hold(0.5)
        cal.loop.hold_while(in_place)
        cal.hold(HOLD_S)
        for frame in cal.frames(FRAMES):
            det = _nearest(cal.loop.hold_while(lambda image=frame.image: detector(image)), bench.reference_pixel)
            if det is not None:
                found.append(det)
        if cal.plant.ground_truth:
            camera = pinhole_model((twin or bench).gripper)
            seen = project_centroids(cell, cal.loop.gripper_pose(), camera).get(obj.name)
            truth = None if seen is None else (float(seen[0]), float(seen[1]))
    if not found:
        raise ObjectNotSeen(f"no object under the jaws in {FRAMES} gripper frames at Z_move {cls.travel_height:.3f} m "
                            f"(centre one between the open jaws, below the tool at ({pose.x:.3f}, {pose.y:.3f}) m)")
    centroids = np.array([d.centroid for d in found])
    median = np.median(centroids, axis=0)
    spread = float(np.max(np.hypot(*(centroids - median).T)))
    return ReferencePixel((float(median[0]), float(median[1])), spread, found[0].label, truth)
