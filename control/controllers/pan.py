"""Pan et al. 2018's three servo controllers behind the bench's controller interface.

- `ibvs`: classical IBVS, eqs. 3-6: v = -lambda L+ e in the camera frame (control/servo/ibvs.py),
  through the hand-eye transform to the tool and the arm's Jacobian to joint velocities
  (control/servo/arm_velocity.py); the joint target moves by qdot * Ts each period.
- `fcmac_ts`: the FCMAC-T-S of eqs. 13-20 (control/learning/fcmac_ts.py), trained on IBVS runs by
  `hil train fcmac`: the pixel feature error in, the joint angle variation of the period out. No
  interaction matrix, no pseudo-inverse.
- `cmac`: the classical CMAC baseline (control/learning/cmac.py), the same way.

Each is a servo controller (`task_kind = "servo"`): one `ServoTask` per start pose; the bench hands
it the S-FRA feature points every period and judges convergence itself. The scenario's
[controller] table sets the options (`parse_options`; one line for anything wrong).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from control.controllers.interface import (
    Controller,
    ControllerInput,
    ControllerOptionError,
    ControllerOutput,
    ControllerSetup,
    Event,
    Internal,
    Task,
)
from control.learning import ModelFileError, load_model
from control.servo import AdaptiveGain, FastJacobian, IbvsLaw, IbvsOptions, JointVelocity, SingularInteraction
from control.servo_task import ServoTask

#: where a camera with no better knowledge believes the features are: see `IbvsSettings.depth`
DEPTH_SOURCES: tuple[str, ...] = ("constant", "estimated", "true")


def _option(options: Mapping[str, Any], key: str, kind: type | tuple[type, ...], default: Any,
            check: Any = None, expected: str = "") -> Any:
    """One [controller] option, its type and range checked (`ControllerOptionError`)."""
    value = options.get(key, default)
    ok = isinstance(value, kind) and not isinstance(value, bool)
    if value is not None and (not ok or (check is not None and not check(value))):
        raise ControllerOptionError(f"[controller] {key}: expected {expected or kind}, got {value!r}")
    return value


def _positive(value: float) -> bool:
    return value > 0 and math.isfinite(value)


def _no_other_keys(name: str, options: Mapping[str, Any], known: tuple[str, ...]) -> None:
    extra = sorted(set(options) - set(known))
    if extra:
        raise ControllerOptionError(f"[controller] {extra[0]}: not an option of controller {name!r} "
                                    f"(its options: {', '.join(known)})")


@dataclass(frozen=True)
class IbvsSettings:
    """The `ibvs` controller's options: the law's (`IbvsOptions`), where depth comes from, J damping.

    `depth`: "constant" (each point's depth at the goal, Z*), "estimated" (the ray of each feature
    intersected with the targets' plane from the arm's forward kinematics) or "true" (the emulated
    bench's ground truth; refused on a physical bench).
    """

    law: IbvsOptions
    depth: str
    damping: float


@dataclass(frozen=True)
class LearnedSettings:
    """The learned controllers' options: the model file."""

    model: Path


class _ServoController(Controller):
    """What the three share: the task, the feature vector's checks, the recorded joint step."""

    task_kind = "servo"
    vision_labels = "pan"
    travel_height = 0.30

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        self.task: ServoTask | None = None

    def begin(self, task: Task) -> None:
        """Servo to `task`'s desired image from wherever the arm is."""
        if not isinstance(task, ServoTask):
            raise TypeError(f"controller {self.name!r} servos (a ServoTask), got {type(task).__name__}")
        self.task = task

    def wants_view(self) -> bool:
        """Every period: the feature error is the controller's only input."""
        return True

    def _failed(self, message: str) -> ControllerOutput:
        return ControllerOutput("hold", "failed", "servo", events=(Event("ERROR", message),))

    def _running(self, inp: ControllerInput, dq: np.ndarray, internals: tuple[Internal, ...]) -> ControllerOutput:
        """The joint target planned + dq (a new array: `dq` may be a buffer the next step overwrites)."""
        target = inp.planned + dq
        if not math.isfinite(sum(target.tolist())):
            return self._failed(f"{self.name}: a non-finite joint command ({dq.tolist()}); stopped")
        return ControllerOutput("hold", "running", "servo", joints=target, internals=internals)


class IbvsController(_ServoController):
    """Classical IBVS (Pan eqs. 3-6) with the options of a servo library (see `parse_options`)."""

    name: ClassVar[str] = "ibvs"

    @classmethod
    def parse_options(cls, options: Mapping[str, Any]) -> IbvsSettings:
        """gain [1/s] (0.8), interaction ("current" | "desired" | "mean"), depth ("constant" |
        "estimated" | "true"), adaptive = {l0, linf, slope0} (none), max_linear [m/s], max_angular
        [rad/s] (0.15, 1.0; the twist is scaled as a whole), damping of the Jacobian inverse (0)."""
        known = ("gain", "interaction", "depth", "adaptive", "max_linear", "max_angular", "damping")
        _no_other_keys(cls.name, options, known)
        gain = float(_option(options, "gain", (int, float), 0.8, _positive, "a gain > 0 [1/s]"))
        interaction = _option(options, "interaction", str, "current", lambda v: v in ("current", "desired", "mean"),
                              '"current", "desired" or "mean"')
        depth = _option(options, "depth", str, "estimated", lambda v: v in DEPTH_SOURCES,
                        ", ".join(f'"{d}"' for d in DEPTH_SOURCES))
        adaptive = _option(options, "adaptive", dict, None, None, "a table {l0, linf, slope0}")
        max_linear = _option(options, "max_linear", (int, float), 0.15, _positive, "a speed > 0 [m/s]")
        max_angular = _option(options, "max_angular", (int, float), 1.0, _positive, "a speed > 0 [rad/s]")
        damping = float(_option(options, "damping", (int, float), 0.0, lambda v: v >= 0, "a damping >= 0"))
        keys = {"l0": "gain_at_zero", "linf": "gain_at_infinity", "slope0": "slope_at_zero"}
        if adaptive is not None and set(adaptive) != set(keys):
            raise ControllerOptionError(f"[controller] adaptive: expected a table with l0, linf and slope0, "
                                        f"got {sorted(adaptive)}")
        try:
            adaptive_gain = None if adaptive is None else AdaptiveGain(**{keys[k]: v for k, v in adaptive.items()})
            law = IbvsOptions(gain=gain, interaction=interaction, adaptive=adaptive_gain,
                              max_linear=None if max_linear is None else float(max_linear),
                              max_angular=None if max_angular is None else float(max_angular))
        except (TypeError, ValueError) as exc:
            raise ControllerOptionError(f"[controller] {exc}") from None
        return IbvsSettings(law, depth, damping)

    @classmethod
    def needs_ground_truth(cls, options: Any) -> bool:
        """depth = "true" reads the emulated bench's true depths."""
        return isinstance(options, IbvsSettings) and options.depth == "true"

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        self.settings: IbvsSettings = setup.options if setup.options is not None else self.parse_options({})
        if setup.camera_matrix is None or setup.tool_from_camera is None:
            raise ValueError("ibvs: the bench gave no camera intrinsics and hand-eye transform")
        self.camera_matrix, self.tool_from_camera = setup.camera_matrix, setup.tool_from_camera
        self.joints = JointVelocity(setup.arm, setup.tool_from_camera, damping=self.settings.damping)
        self.law: IbvsLaw | None = None
        # the estimated depth: the camera's pose from the arm's forward kinematics, in buffers
        self._pose = FastJacobian(setup.arm)
        self._camera_rotation = np.asarray(setup.tool_from_camera[:3, :3], dtype=float)
        self._camera_offset = np.asarray(setup.tool_from_camera[:3, 3], dtype=float)
        self._inverse_focal = 1.0 / np.diag(self.camera_matrix)[:2]
        self._principal = np.asarray(self.camera_matrix[:2, 2], dtype=float)

    def begin(self, task: Task) -> None:
        """A fresh law on this task's desired image and depths."""
        super().begin(task)
        assert self.task is not None
        self.law = IbvsLaw(self.settings.law, self.camera_matrix, self.task.desired, self.task.desired_depth)

    def _depth(self, inp: ControllerInput, features: np.ndarray) -> np.ndarray | str:
        """The depth of each feature point [m] by the configured source, or why there is none."""
        task = self.task
        assert task is not None
        source = self.settings.depth
        if source == "constant":
            return task.desired_depth
        if source == "true":
            if inp.feature_depths is None:
                return "depth = \"true\" needs the emulated bench's ground truth (this bench has none)"
            return inp.feature_depths
        # the ray of pixel (u, v) is R_wc (x, y, 1); it meets z = plane_z at the depth
        # Z = (plane_z - o_z) / (r3 . (x, y, 1)), r3 the world z row of R_wc = R_wt R_tc
        # (plain floats: for 4 points this is a few microseconds, numpy's call overhead is not)
        self._pose.update(inp.positions)
        up = self._pose.tool_rotation[2]
        r1, r2, r3 = (up @ self._camera_rotation).tolist()
        height = task.plane_z - float(up @ self._camera_offset) - float(self._pose.tool_position[2])
        (fx_inv, fy_inv), (cx, cy) = self._inverse_focal.tolist(), self._principal.tolist()
        rays = [r1 * (u - cx) * fx_inv + r2 * (v - cy) * fy_inv + r3 for u, v in features.tolist()]
        if not all(ray < 0.0 if height < 0.0 else ray > 0.0 for ray in rays):
            return "the estimated depth is not positive: the camera does not look at the targets' plane"
        depth = np.array([height / ray for ray in rays])
        if not np.all(np.isfinite(depth) & (depth > 0)):
            return "the estimated depth is not positive: the camera does not look at the targets' plane"
        return depth

    def step(self, inp: ControllerInput) -> ControllerOutput:
        """v = -lambda L+ e (eq. 4), qdot = J+ V v (eqs. 5-6), the joint target moved by qdot * Ts."""
        assert self.law is not None and inp.features is not None, "begin(task) and features first"
        depth = self._depth(inp, inp.features)
        if isinstance(depth, str):
            return self._failed(f"ibvs: {depth}")
        try:
            law = self.law.step(inp.features, depth)
        except SingularInteraction as exc:
            return self._failed(f"ibvs: {exc}")
        qdot = self.joints.solve(inp.positions, law.twist)
        internals = (
            Internal("camera_twist", ("vx", "vy", "vz", "wx", "wy", "wz"), tuple(law.twist.tolist())),
            Internal("ibvs_singular_values", tuple(f"s{i + 1}" for i in range(len(law.singular_values))),
                     tuple(law.singular_values.tolist())),
            Internal("ibvs", ("rank", "gain", "saturated"), (float(law.rank), law.gain, float(law.saturated))),
        )
        return self._running(inp, qdot * inp.period_s, internals)


class _LearnedController(_ServoController):
    """A model file's map from the pixel feature error to the joint variation of one period."""

    kind: ClassVar[str]

    @classmethod
    def parse_options(cls, options: Mapping[str, Any]) -> LearnedSettings:
        """model: the model file `hil train` wrote (required)."""
        _no_other_keys(cls.name, options, ("model",))
        model = _option(options, "model", str, "", None, "a model file path")
        if not model:
            raise ControllerOptionError(f"[controller] model: controller {cls.name!r} needs a model file "
                                        f"(`hil train {cls.kind.split('_')[0]} RUN.mcap --out MODEL`)")
        try:
            load_model(Path(model).expanduser(), kind=cls.kind)
        except ModelFileError as exc:
            raise ControllerOptionError(f"[controller] model: {exc}") from None
        return LearnedSettings(Path(model).expanduser())

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        if setup.options is None:
            raise ControllerOptionError(f"[controller] model: controller {self.name!r} needs a model file")
        self.settings: LearnedSettings = setup.options
        self.model = load_model(self.settings.model, expected_outputs=tuple(setup.joint_names), kind=self.kind)
        self._error = np.zeros(len(self.model.layout.names))

    def begin(self, task: Task) -> None:
        """Check the model was trained on this task's feature layout (one line if not)."""
        super().begin(task)
        assert self.task is not None
        if tuple(self.model.layout.names) != self.task.error_names:
            raise ModelFileError(f"{self.settings.model}: model inputs ({', '.join(self.model.layout.names)}) do "
                                 f"not match the task's features ({', '.join(self.task.error_names)})")

    def step(self, inp: ControllerInput) -> ControllerOutput:
        """Theta = model(s - s*) (eq. 20): the joint variation of this period, no matrix inverted."""
        assert self.task is not None and inp.features is not None, "begin(task) and features first"
        np.subtract(inp.features, self.task.desired, out=self._error.reshape(-1, 2))
        return self._running(inp, self.model.predict(self._error), ())


class FcmacTsController(_LearnedController):
    """FCMAC-T-S (Pan eqs. 13-20), trained by `hil train fcmac`."""

    name: ClassVar[str] = "fcmac_ts"
    kind: ClassVar[str] = "fcmac_ts"


class CmacController(_LearnedController):
    """The classical CMAC baseline, trained by `hil train cmac`."""

    name: ClassVar[str] = "cmac"
    kind: ClassVar[str] = "cmac"
