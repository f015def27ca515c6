"""The servo job (Pan et al. 2018, Sec. V): teach the desired image at the goal, then servo from each start.

The arm goes to the goal pose and the eye-in-hand camera's S-FRA feature points (Sec. III, the
centroids of eq. 11) become the desired image s* ("teach by showing": the same camera and
recogniser, so their biases cancel), with each point's depth from the arm's forward kinematics.
Then, for each start pose, the arm goes there and the controller servos, one step per control
period, until the mean feature error is under the tolerance (converged), the step budget is spent,
a feature is lost or the controller gives up. Each start records its desired image and depths
(`/controller/servo_goal`, and as points over the gripper camera in replay:
`/controller/detections_gripper_desired`); every servo period the feature points
(`/controller/detections_gripper_features`), the feature error (`/controller/feature_error`)
and the joint step commanded (`/controller/joint_step`, and as a velocity `/controller/joint_velocity`):
the (feature error -> joint variation) pairs `hil train` learns from.

Before the arm moves, every pose is checked: reachable by the arm model, and all targets inside
the camera image from it (a scenario with targets out of view is one line, not a run).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np

from control.controllers import Controller, ControllerInput, Internal
from control.kinematics import ToolPose, forward
from control.servo_task import ServoTask, feature_error_names, mean_feature_error
from control.vision.classifier import ShapeClassifier
from control.vision.segmentation import DEFAULT_COLOURS, ColourClass
from control.vision.sfra import sfra
from hil.run.cameras import gripper_mount, pinhole_model
from hil.run.config import BenchConfig, ScenarioConfig
from hil.run.detector import load_shape_model
from hil.run.file_schemas import Servo
from hil.run.loop import BenchLoop
from hil.run.plant import Plant
from hil.run.result import RunResult, ServoOutcome
from hil.run.supervisor import SafetyStop
from hil.run.tasks import RunError
from sim_backends.pinhole import GripperCameraMount
from sim_backends.workcell import WorkCell

#: a target's shape -> the S-FRA label its contour is classified as (Pan's four classes)
SFRA_LABEL = {"triangle": "triangle", "circle": "circle", "cross": "cross", "rectangle": "square"}
#: the tracking window's margin around the targets' last outlines [px] (far more than a period's motion)
WINDOW_MARGIN_PX = 40
#: how far inside the image every target's centre must be from each pose, checked before the run [px]
VIEW_MARGIN_PX = 25.0
#: the spread of Fig. 17's new starts around the training lines: radius fraction and angle [rad]
NEAR_RADIUS = (0.55, 0.95)
NEAR_ANGLE = 0.25
#: the joint speed [rad/s] a move to a pose is timed for (the fastest joint's share), and its bounds [s]
MOVE_SPEED = 0.3
MOVE_TIME = (0.4, 3.0)


def servo_starts(servo: Servo, seed: int) -> list[tuple[str, ToolPose]]:
    """The start poses: Sec. V.E's training points (`lines` on a circle of `radius` around the goal in
    its plane), Fig. 17's `count` seeded new starts near those lines, or the scenario's own list."""
    gx, gy, gz, gyaw = servo.goal
    if isinstance(servo.starts, list):
        return [(f"start {i + 1}", ToolPose(*p)) for i, p in enumerate(servo.starts)]
    lines = servo.lines
    angles = [2 * math.pi * k / lines for k in range(lines)]
    if servo.starts == "training":
        return [(f"line {k + 1}", ToolPose(gx + servo.radius * math.cos(a), gy + servo.radius * math.sin(a), gz, gyaw))
                for k, a in enumerate(angles)]
    rng = np.random.default_rng(seed)
    out = []
    for i in range(servo.count):
        a = angles[int(rng.integers(lines))] + float(rng.uniform(-NEAR_ANGLE, NEAR_ANGLE))
        r = servo.radius * float(rng.uniform(*NEAR_RADIUS))
        out.append((f"new start {i + 1}", ToolPose(gx + r * math.cos(a), gy + r * math.sin(a), gz, gyaw)))
    return out


def _expected_colours(cell: WorkCell) -> dict[str, ColourClass]:
    """S-FRA's eq. 12 colour for each target's label (one target per label: the features must be unique)."""
    classes = {c.name: c for c in DEFAULT_COLOURS}
    out: dict[str, ColourClass] = {}
    for t in cell.targets:
        label = SFRA_LABEL[t.shape]
        if label in out:
            raise RunError(f"work cell: two targets are {label}s; S-FRA needs one target per shape")
        if t.colour not in classes:
            raise RunError(f"work cell: target {t.name}: S-FRA knows the colours {', '.join(classes)}, not {t.colour}")
        out[label] = classes[t.colour]
    return out


class FeaturePoints:
    """The task's feature points in a frame: S-FRA's detections of each target, in the targets' order.

    Once every target has been found, the next frame is searched only in a window around where
    they were (their contours' bounding box grown by WINDOW_MARGIN_PX), as a tracking window: S-FRA
    on a quarter of the frame costs a quarter. A target cut by the window's edge is dropped by
    S-FRA's border rule, so any miss falls back to the whole frame at once. With several
    detections of one label, the one nearest where that point was last is kept (the largest at first).
    """

    def __init__(self, cell: WorkCell, classifier: ShapeClassifier) -> None:
        self.targets = cell.targets
        self.labels = tuple(SFRA_LABEL[t.shape] for t in self.targets)
        self.expected = _expected_colours(cell)
        self.classifier = classifier
        self.last: np.ndarray | None = None
        self.window: tuple[int, int, int, int] | None = None  # x0, y0, x1, y1 [px]

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """(N, 2) [px] (NaN rows for the points not found) and the names of the missing targets."""
        if self.window is not None:
            points, missing = self._search(image, self.window)
            if not missing:
                return points, missing
        return self._search(image, None)

    def _search(self, image: np.ndarray, window: tuple[int, int, int, int] | None) -> tuple[np.ndarray, list[str]]:
        x0, y0, x1, y1 = window or (0, 0, image.shape[1], image.shape[0])
        offset = np.array([x0, y0], dtype=float)
        found: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {}
        for d in sfra(image[y0:y1, x0:x1], self.classifier, self.expected):
            found.setdefault(d.label, []).append((d.area, np.array(d.centroid) + offset,
                                                  d.contour.reshape(-1, 2) + offset))
        points = np.full((len(self.targets), 2), np.nan)
        outlines = []
        missing = []
        for i, (target, label) in enumerate(zip(self.targets, self.labels, strict=True)):
            candidates = found.get(label, [])
            if not candidates:
                missing.append(target.name)
                continue
            if self.last is not None and np.all(np.isfinite(self.last[i])):
                best = min(candidates, key=lambda c: float(np.hypot(*(c[1] - self.last[i]))))
            else:
                best = max(candidates, key=lambda c: c[0])
            points[i] = best[1]
            outlines.append(best[2])
        if missing:
            self.window = None
            return points, missing
        self.last = points.copy()
        lo, hi = np.min(np.vstack(outlines), axis=0), np.max(np.vstack(outlines), axis=0)
        height, width = image.shape[:2]
        self.window = (max(0, int(lo[0] - WINDOW_MARGIN_PX)), max(0, int(lo[1] - WINDOW_MARGIN_PX)),
                       min(width, int(hi[0] + WINDOW_MARGIN_PX) + 1), min(height, int(hi[1] + WINDOW_MARGIN_PX) + 1))
        return points, missing


def _plane_depths(camera: np.ndarray, pixels: np.ndarray, matrix: np.ndarray, plane_z: float) -> np.ndarray:
    """The depth [m] along the optical axis of each pixel's ray where it meets the plane z = plane_z."""
    xy = (pixels - matrix[:2, 2]) / np.diag(matrix)[:2]
    rays = np.c_[xy, np.ones(len(xy))] @ camera[:3, :3].T
    return (plane_z - camera[2, 3]) / rays[:, 2]


class ServoJob:
    """Teach the goal's image, then servo from every start (`[servo]` of the scenario file)."""

    needs_gripper = False

    def __init__(self, bench: BenchConfig, scenario: ScenarioConfig, cell: WorkCell, controller: type[Controller],
                 plant: type[Plant], progress: TextIO | None) -> None:
        """Checks that need no arm: targets in the cell, every pose reachable with all targets in view,
        then the S-FRA shape model (trained on an emulated bench if missing)."""
        from hil.tools.train_shapes import default_model_path

        if not cell.targets:
            raise RunError(f"{scenario.path}: scenario.workcell: a servo job needs targets on the table "
                           '(workcell = "pan", or a work-cell file with [[targets]])')
        if controller.needs_ground_truth(scenario.controller_options) and not plant.ground_truth:
            raise RunError(f"{scenario.path}: [controller]: {controller.name!r} with these options needs the "
                           f"emulated bench's ground truth; a {bench.kind} bench has none")
        self.bench, self.scenario, self.cell, self.servo = bench, scenario, cell, scenario.servo
        self.goal = ToolPose(*self.servo.goal)
        self.starts = servo_starts(self.servo, scenario.seed)
        self.mount = gripper_mount(bench, controller.travel_height)
        _expected_colours(cell)
        self._check_views()
        model = load_shape_model(bench, controller.vision_labels, progress or sys.stderr, plant.trains_missing_model,
                                 path=default_model_path(controller.vision_labels))
        self.features = FeaturePoints(cell, model)
        self.names = tuple(t.name for t in cell.targets)
        self.goal_joints: np.ndarray | None = None  # where the goal's image was taught [rad]

    def _check_views(self) -> None:
        """Each pose reachable, and every target's centre inside the image (with a margin) from it."""
        camera = pinhole_model(self.bench.gripper)
        centres = np.array([(*t.position, self.servo.plane_z) for t in self.cell.targets])
        q = np.zeros(self.bench.arm.dh.n)
        for name, pose in [("servo.goal", self.goal), *((f"servo.starts: {n}", p) for n, p in self.starts)]:
            ik = self.bench.arm.solve(pose, q)
            if not ik.ok or ik.q is None:
                raise RunError(f"{self.scenario.path}: {name} ({pose.x:.3f}, {pose.y:.3f}, {pose.z:.3f}) m is out "
                               f"of the arm's reach: {ik.reason}")
            pixels = camera.project_points(self.mount.camera_pose(forward(self.bench.arm.dh, ik.q)), centres)
            inside = np.all(np.isfinite(pixels), axis=1) & (pixels[:, 0] >= VIEW_MARGIN_PX) & (
                pixels[:, 1] >= VIEW_MARGIN_PX) & (pixels[:, 0] < camera.width - VIEW_MARGIN_PX) & (
                pixels[:, 1] < camera.height - VIEW_MARGIN_PX)
            if not np.all(inside):
                out = ", ".join(f"{t.name} at ({u:.0f}, {v:.0f}) px" for t, (u, v), ok in
                                zip(self.cell.targets, pixels, inside, strict=True) if not ok)
                raise RunError(f"{self.scenario.path}: {name}: targets out of view from this pose: {out} "
                               f"(the image is {camera.width}x{camera.height} px)")

    def count_into(self, result: RunResult) -> None:
        """The run's total before it starts: the starts to servo from."""
        result.starts_total = len(self.starts)

    def start_line(self) -> str:
        """The run-start log's count."""
        return f"{len(self.starts)} starts"

    def progress_line(self, result: RunResult) -> str:
        """The progress line's count."""
        return f"{sum(s.converged for s in result.servos)}/{len(self.starts)} converged"

    def end_line(self, result: RunResult) -> str:
        """The run-end log's outcome."""
        worst = max((s.final_error_px for s in result.servos), default=float("nan"))
        return f"{self.progress_line(result)}, worst final error {worst:.3f} px"

    def run(self, loop: BenchLoop, result: RunResult, show: Callable[[], None]) -> None:
        """The goal's image as s*, then one servo per start."""
        self._move(loop, self.goal)
        self.goal_joints = loop.state.positions.copy()
        self._look(loop)  # the whole frame: finds the targets and sets the tracking window
        desired, missing = self._look(loop)  # s* as the servo will measure it: in the window
        if missing:
            raise SafetyStop("vision", f"goal pose: S-FRA does not recognise {', '.join(missing)}; no desired image")
        camera = forward(loop.arm.dh, loop.state.positions) @ loop.parts.tool_from_camera
        depth = _plane_depths(camera, desired, self.bench.gripper.matrix, self.servo.plane_z)
        loop.log("INFO", "servo", "desired image: " + ", ".join(
            f"{n} ({u:.1f}, {v:.1f}) px at {z:.3f} m" for n, (u, v), z in zip(self.names, desired, depth, strict=True)))
        for name, pose in self.starts:
            self._move(loop, pose)
            task = ServoTask(name, self.names, desired, depth, self.servo.plane_z, self.servo.tolerance_px)
            outcome = self._servo(loop, task, result.step_times_s)
            result.servos.append(outcome)
            loop.log("INFO" if outcome.converged else "WARNING", "servo",
                     f"{name}: {outcome.reason} ({outcome.initial_error_px:.2f} -> {outcome.final_error_px:.3f} px "
                     f"in {outcome.steps} steps)")
            show()

    def _move(self, loop: BenchLoop, pose: ToolPose) -> None:
        """A minimum-jerk joint move to `pose`, timed by its largest joint change (a short hop between
        neighbouring starts does not take the 2 s of a move across the workspace). Once the goal is
        reached, each start's IK is solved near the goal's joints, not near wherever the last servo
        left the arm (a controller that wandered off must not pick the next start's elbow)."""
        near = self.goal_joints
        ik = loop.arm.solve(pose, loop.state.positions if near is None else near)
        span = float(np.max(np.abs(ik.q - loop.state.positions))) if ik.ok and ik.q is not None else 0.0
        loop.move_to(pose, float(np.clip(span / MOVE_SPEED, *MOVE_TIME)), near=near)

    def _look(self, loop: BenchLoop) -> tuple[np.ndarray, list[str]]:
        frame = loop.plant.gripper.read()
        loop.supervisor.camera("gripper", frame.stamp, loop.plant.camera_now(), frame.image)
        return self.features(frame.image)

    def _true_depths(self, loop: BenchLoop) -> np.ndarray | None:
        """Each target's depth in the true camera frame [m] on a plant with ground truth, else None."""
        if not loop.plant.ground_truth:
            return None
        camera = loop.gripper_pose()
        centres = np.array([(*t.position, self.servo.plane_z) for t in self.cell.targets])
        return (centres - camera[:3, 3]) @ camera[:3, 2]

    def _servo(self, loop: BenchLoop, task: ServoTask, step_times: list[float]) -> ServoOutcome:
        controller, names = loop.controller, feature_error_names(task.labels)
        try:
            controller.begin(task)
        except ValueError as exc:
            raise SafetyStop("controller", f"{task.name}: {exc}") from None
        loop.telemetry.internals([Internal("servo_goal", (*(f"{a}_{n}" for n in task.labels for a in ("u", "v")),
                                                           *(f"z_{n}" for n in task.labels)),
                                           (*task.desired.ravel().tolist(), *task.desired_depth.tolist()))])
        points = tuple(f"{a}{i}" for i in range(len(task.labels)) for a in "uv")
        loop.telemetry.internals([Internal("detections_gripper_desired", points, tuple(task.desired.ravel().tolist()))])
        errors: list[float] = []
        steps, reason = 0, ""
        while True:
            features, missing = self._look(loop)
            if missing:
                reason = f"lost {', '.join(missing)} after {steps} steps"
                break
            error = mean_feature_error(features, task.desired)
            errors.append(error)
            e = (features - task.desired).ravel()
            loop.telemetry.internals([Internal("feature_error", (*names, "mean_px"), (*e.tolist(), error)),
                                      Internal("detections_gripper_features", points,
                                               tuple(features.ravel().tolist()))])
            if error < task.tolerance_px:
                reason = f"converged under {task.tolerance_px:g} px"
                break
            if steps >= self.servo.max_steps:
                reason = f"not converged in {steps} steps"
                break
            st = loop.state
            inp = ControllerInput(loop.clock.periods, loop.clock.now(), loop.period_s, st.positions, st.velocities,
                                  st.planned, st.gripper, features=features, feature_depths=self._true_depths(loop))
            t0 = time.perf_counter()
            out = controller.step(inp)
            step_times.append(time.perf_counter() - t0)
            for event in out.events:
                loop.log(event.level, "controller", f"{task.name}: {event.message}")
            loop.telemetry.internals(out.internals)
            if out.status != "running" or out.joints is None:
                reason = f"controller stopped: {out.events[0].message if out.events else out.state}"
                break
            step = (out.joints - st.planned).tolist()
            loop.telemetry.internals([Internal("joint_step", loop.driver.joint_names, tuple(step)),
                                      Internal("joint_velocity", loop.driver.joint_names,
                                               tuple(v / loop.period_s for v in step))])
            loop.act(out.joints)
            steps += 1
        converged = reason.startswith("converged")
        return ServoOutcome(task.name, converged, errors[0] if errors else math.nan,
                            errors[-1] if errors else math.nan, steps, reason, errors)


def tool_from_camera(mount: GripperCameraMount) -> np.ndarray:
    """The hand-eye transform (4x4): the gripper camera's pose in the tool frame."""
    return mount.camera_pose(np.eye(4))
