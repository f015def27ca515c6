"""Task-level switching of Tsai et al. 2015 (Remarks 1-2): one pick-and-place as a state machine.

One `PickPlaceStateMachine` runs ONE pick-and-place of one object; the bench builds one per
object. Each control period it takes a `TaskObservation` and the sampling time Ts and returns a
`TaskCommand`: the desired end-effector pose of eq. 10 (pitch fixed at -pi/2, Assumption A1),
a gripper command and a record of every internal of the reactive law that produced it.

The states are the rows of `PICK_PLACE_STATES`, in sequence order: one `StateRow` per state
gives the state that follows it, the gripper command, the law (each period's desired pose and
whether the subtask is finished, with its status) and the object kinds the state is for; DONE
and FAILED are rows too, whose law holds the current pose. `state_row` looks a row up.

Switching rule (Remark 1): the machine leaves a state only when its subtask is finished AND the
arm has been stationary for `stationary_periods_required` consecutive periods; at most one
switch per period. It switches to the first row along `next` that is for the task's kind
(`next_state`), and the reason names every row passed over with its `skip_reason`: a sphere
skips ALIGN_WITH_HOLE, which is for cubes only. Failures (object lost for too long, a state's
timeout) switch to FAILED at once, without waiting for stationarity. Every switch appends a
`Transition` whose reason says why, in words and numbers.

Every motion is a reactive law, so bounded and smooth: f2 on the 3-D error e_w = X_t - X_e to
the state's target point X_t (vertical motions keep the x, y latched when the state began), f1
on the image error in ALIGN_OBJECT with Z_d = Z_move (Remark 2), f3 on the yaw error. A state
that does not turn the wrist holds the yaw it had when it began, through f3.

Conventions (those of `control.reactive_laws`): `object_angle` is the cube's orientation
relative to the gripper camera in the sense of the tool yaw, so turning the tool by +e removes
an error e; angles of a cube or square hole are compared modulo pi/2.

Pure: no I/O, no clock; Ts is an argument of `step`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from control.frozen_init import fast_frozen_init
from control.reactive import TABLE_V_F1, TABLE_V_F1_IDEAL, TABLE_V_F2, TABLE_V_F3, ReactiveFunction, ReactiveParams
from control.reactive_laws import (
    CUBE_PERIOD,
    NO_SYMMETRY_PERIOD,
    TABLE_V_THETA_REF,
    TABLE_V_X_REF,
    DesiredPose,
    ReactiveStep,
    _checked_floats,
    _pbvs_step_floats,
    angular_velocity,
    ibvs_velocity,
    image_error,
    orientation_error_ibvs,
    orientation_error_pbvs,
    pose_update,
)

__all__ = [
    "PICK_PLACE_STATES",
    "GripperCommand",
    "LawStep",
    "ObjectKind",
    "PickPlaceConfig",
    "PickPlaceStateMachine",
    "PickPlaceTask",
    "StateLaw",
    "StateRow",
    "TaskCommand",
    "TaskInternals",
    "TaskObservation",
    "TaskState",
    "Transition",
    "gripper_closure",
    "jaw_reports",
    "next_state",
    "state_row",
    "table_v_functions",
]

ObjectKind = Literal["sphere", "cube"]
GripperCommand = Literal["open", "close", "hold"]

JAW_CLOSED_AT = 0.99
"""A measured jaw closure (0 open .. 1 closed) from which the gripper reports closed."""
JAW_OPEN_AT = 0.01
"""A measured jaw closure up to which the gripper reports open."""
_CLOSURE: dict[str, float | None] = {"open": 0.0, "close": 1.0, "hold": None}


def gripper_closure(command: GripperCommand) -> float | None:
    """The jaw closure target of a gripper command: "open" 0.0, "close" 1.0, "hold" None (keep the last)."""
    try:
        return _CLOSURE[command]
    except KeyError:
        raise ValueError(f"gripper command must be 'open', 'close' or 'hold', got {command!r}") from None


def jaw_reports(closure: float | None) -> tuple[bool, bool]:
    """(closed, open) end-of-travel reports of a measured jaw closure; None (no gripper) reports neither."""
    if closure is None:
        return False, False
    return closure >= JAW_CLOSED_AT, closure <= JAW_OPEN_AT


class TaskState(enum.Enum):
    """States of one pick-and-place. The names are a contract (recordings, the bench, tests)."""

    MOVE_ABOVE_OBJECT = "MOVE_ABOVE_OBJECT"
    ALIGN_OBJECT = "ALIGN_OBJECT"
    DESCEND_TO_PICK = "DESCEND_TO_PICK"
    GRIP = "GRIP"
    LIFT = "LIFT"
    MOVE_TO_HOLE = "MOVE_TO_HOLE"
    ALIGN_WITH_HOLE = "ALIGN_WITH_HOLE"
    DESCEND_TO_PLACE = "DESCEND_TO_PLACE"
    RELEASE = "RELEASE"
    RETREAT = "RETREAT"
    DONE = "DONE"
    FAILED = "FAILED"

    @property
    def terminal(self) -> bool:
        """True for DONE and FAILED."""
        return self._name_ in ("DONE", "FAILED")  # those two members, by name: no look-up of the class's members


def table_v_functions(kind: Literal["hardware_aware", "ideal"] = "hardware_aware",
                      ) -> tuple[ReactiveFunction, ReactiveFunction, ReactiveFunction]:
    """(f1, f2, f3) of Table V: hardware-aware (eq. 7, Fig. 13) or ideal (eq. 6, Fig. 12).

    The ideal set keeps each row's e_max, s_max and epsilon (epsilon is then only the tolerance
    at which a subtask is done); Table V prints an ideal row for f1 only, so the ideal f2 and f3
    are the hardware-aware rows without their s_min band.
    """
    if kind == "hardware_aware":
        return (ReactiveFunction("hardware_aware", TABLE_V_F1), ReactiveFunction("hardware_aware", TABLE_V_F2),
                ReactiveFunction("hardware_aware", TABLE_V_F3))
    if kind == "ideal":
        def ideal(p: ReactiveParams) -> ReactiveFunction:
            return ReactiveFunction("ideal", ReactiveParams(e_max=p.e_max, s_max=p.s_max, epsilon=p.epsilon))

        return ReactiveFunction("ideal", TABLE_V_F1_IDEAL), ideal(TABLE_V_F2), ideal(TABLE_V_F3)
    raise ValueError(f"reactive kind must be 'hardware_aware' or 'ideal', got {kind!r}")


def _default_f1() -> ReactiveFunction:
    return table_v_functions()[0]


def _default_f2() -> ReactiveFunction:
    return table_v_functions()[1]


def _default_f3() -> ReactiveFunction:
    return table_v_functions()[2]


def _finite_float(owner: str, name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    return x


def _finite_vector(owner: str, name: str, value: object, size: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a vector of {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise ValueError(f"{owner}.{name} must have shape ({size},), got {arr.shape}")
    values = arr.tolist()
    if not all(map(math.isfinite, values)):  # np.isfinite(arr).all(), on a few floats
        raise ValueError(f"{owner}.{name} must be finite, got {values}")
    arr.setflags(write=False)
    return arr


def _count(owner: str, name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < minimum:
        raise ValueError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _state_key(owner: str, key: object) -> TaskState:
    if isinstance(key, TaskState):
        state = key
    elif isinstance(key, str) and key in TaskState.__members__:
        state = TaskState[key]
    else:
        raise ValueError(f"{owner}.state_timeouts: unknown state {key!r}")
    if state.terminal:
        raise ValueError(f"{owner}.state_timeouts: {state.name} is terminal and has no timeout")
    return state


@dataclass(frozen=True)
class PickPlaceConfig:
    """Everything the task-level switching needs, explicit and named (SI units, pixels).

    Depths (Remark 2, measured from the table) [m]: `z_move` travel height, `z_pick` grasp
    height, `z_place_ball` / `z_place_cube` release heights for a sphere / a cube.
    `x_ref` [px] and `theta_ref` [rad]: where the object must appear in the gripper camera when
    the tool is right above it, and the cube's reference orientation (Table V: (320, 320), 0).
    `f1` image [px -> m/s], `f2` world [m -> m/s], `f3` angle [rad -> rad/s]: the reactive
    functions (Table V hardware-aware by default; `table_v("ideal")` reproduces Fig. 12); their
    `params.epsilon` is also the tolerance at which IBVS alignment and wrist turns are done.
    `position_tolerance` [m]: |e_w| at which a PBVS move is done; `depth_tolerance` [m]: |Z_e -
    Z_t| at which a vertical move is done. Both must be >= f2's epsilon, inside which a
    hardware-aware f2 stops moving (a smaller tolerance could never be reached).
    `stationary_periods_required` N: consecutive stationary periods before a switch (Remark 1).
    `state_timeout_periods`: periods any one state may last before FAILED; `state_timeouts`
    overrides it per state (keys: TaskState or its name). `lost_object_tolerance_periods`:
    consecutive periods ALIGN_OBJECT tolerates without seeing the object (for a cube: without
    its orientation too); one more and the task FAILS.
    """

    z_move: float = 0.30
    z_pick: float = 0.0
    z_place_ball: float = 0.27
    z_place_cube: float = 0.35
    x_ref: tuple[float, float] = TABLE_V_X_REF
    theta_ref: float = TABLE_V_THETA_REF
    f1: ReactiveFunction = field(default_factory=_default_f1)
    f2: ReactiveFunction = field(default_factory=_default_f2)
    f3: ReactiveFunction = field(default_factory=_default_f3)
    position_tolerance: float = 0.005
    depth_tolerance: float = 0.005
    stationary_periods_required: int = 3
    state_timeout_periods: int = 1500
    state_timeouts: Mapping[TaskState, int] = field(default_factory=dict)
    lost_object_tolerance_periods: int = 25

    def __post_init__(self) -> None:
        owner = "PickPlaceConfig"
        for name in ("z_move", "z_pick", "z_place_ball", "z_place_cube", "theta_ref"):
            object.__setattr__(self, name, _finite_float(owner, name, getattr(self, name)))
        x_ref = _finite_vector(owner, "x_ref", self.x_ref, 2)
        object.__setattr__(self, "x_ref", (float(x_ref[0]), float(x_ref[1])))
        for name in ("f1", "f2", "f3"):
            f = getattr(self, name)
            params = getattr(f, "params", None)
            epsilon = getattr(params, "epsilon", None)
            if not callable(f) or epsilon is None or not math.isfinite(float(epsilon)) or epsilon < 0:
                raise ValueError(f"{owner}.{name} must be a ReactiveFunction (callable with params.epsilon >= 0), "
                                 f"got {f!r}")
        eps2 = float(self.f2.params.epsilon)
        for name in ("position_tolerance", "depth_tolerance"):
            tol = _finite_float(owner, name, getattr(self, name))
            if tol <= 0.0:
                raise ValueError(f"{owner}.{name} must be positive, got {tol!r}")
            if tol < eps2 * (1.0 - 1e-9):
                raise ValueError(f"{owner}.{name} ({tol * 1e3:.2f} mm) is below f2's dead band epsilon "
                                 f"({eps2 * 1e3:.2f} mm): the motion would stop before the subtask is done")
            object.__setattr__(self, name, tol)
        object.__setattr__(self, "stationary_periods_required",
                           _count(owner, "stationary_periods_required", self.stationary_periods_required, 1))
        object.__setattr__(self, "state_timeout_periods",
                           _count(owner, "state_timeout_periods", self.state_timeout_periods, 1))
        object.__setattr__(self, "lost_object_tolerance_periods",
                           _count(owner, "lost_object_tolerance_periods", self.lost_object_tolerance_periods, 0))
        if not isinstance(self.state_timeouts, Mapping):
            raise ValueError(f"{owner}.state_timeouts must be a mapping state -> periods, got {self.state_timeouts!r}")
        timeouts = {_state_key(owner, k): _count(owner, f"state_timeouts[{k!r}]", v, 1)
                    for k, v in self.state_timeouts.items()}
        object.__setattr__(self, "state_timeouts", timeouts)

    @classmethod
    def table_v(cls, kind: Literal["hardware_aware", "ideal"] = "hardware_aware", **overrides: object,
                ) -> PickPlaceConfig:
        """The defaults with the Table V reactive functions of `kind`, plus any field overrides."""
        f1, f2, f3 = table_v_functions(kind)
        fields: dict[str, object] = {"f1": f1, "f2": f2, "f3": f3}
        fields.update(overrides)
        return cls(**fields)  # type: ignore[arg-type]

    def timeout_for(self, state: TaskState) -> int:
        """Periods `state` may last before the task FAILS."""
        if not self.state_timeouts:  # the usual case, without hashing the state (a Python-level Enum hash)
            return self.state_timeout_periods
        return self.state_timeouts.get(state, self.state_timeout_periods)

    def z_place(self, kind: ObjectKind) -> float:
        """Release height for an object of `kind` [m]."""
        return self.z_place_cube if kind == "cube" else self.z_place_ball


@dataclass(frozen=True)
class PickPlaceTask:
    """One object to move: its kind, where the overhead camera saw it, and its hole.

    `object_xy` [m]: the object's approximate world position (overhead camera); `hole_xy` [m]: the
    matching hole's world position; `hole_theta` [rad]: the square hole's orientation theta_s,
    required for a cube (ignored for a sphere, whose round hole has none).
    """

    kind: ObjectKind
    object_xy: tuple[float, float]
    hole_xy: tuple[float, float]
    hole_theta: float | None = None

    def __post_init__(self) -> None:
        owner = "PickPlaceTask"
        if self.kind not in ("sphere", "cube"):
            raise ValueError(f"{owner}.kind must be 'sphere' or 'cube', got {self.kind!r}")
        for name in ("object_xy", "hole_xy"):
            v = _finite_vector(owner, name, getattr(self, name), 2)
            object.__setattr__(self, name, (float(v[0]), float(v[1])))
        if self.kind == "cube":
            if self.hole_theta is None:
                raise ValueError(f"{owner}.hole_theta is required for a cube (the square hole's orientation)")
            object.__setattr__(self, "hole_theta", _finite_float(owner, "hole_theta", self.hole_theta))
        elif self.hole_theta is not None:
            object.__setattr__(self, "hole_theta", _finite_float(owner, "hole_theta", self.hole_theta))


def _optional_vector(value: object, size: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.array(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"TaskObservation.object_pixel must have shape ({size},) or be None, got {arr.shape}")
    if not all(map(math.isfinite, arr.tolist())):
        return None
    arr.setflags(write=False)
    return arr


@fast_frozen_init
@dataclass(frozen=True)
class TaskObservation:
    """What the bench measured in one period.

    `x_e` (3,) tool position [m] and `theta_e` tool yaw [rad] (both must be finite);
    `stationary`: the arm is still (from measured joint velocities); `stationary_periods`: if the
    bench counts consecutive stationary periods itself, that count (otherwise the machine counts
    `stationary` flags); `object_pixel` (2,) [px]: the object's centroid in the gripper camera, or
    None if not seen (a non-finite value counts as not seen); `object_angle` [rad]: the cube's
    orientation in the image, relative to the tool (None for a sphere, or when unknown; non-finite
    counts as unknown); `gripper_closed` / `gripper_open`: the gripper's end-of-travel reports.
    """

    x_e: np.ndarray
    theta_e: float
    stationary: bool
    object_pixel: np.ndarray | None
    object_angle: float | None
    gripper_closed: bool
    gripper_open: bool
    stationary_periods: int | None = None

    def __post_init__(self) -> None:
        owner = "TaskObservation"
        d = self.__dict__  # the fields' own entries (no descriptors): what object.__setattr__ would write
        d["x_e"] = _finite_vector(owner, "x_e", self.x_e, 3)
        d["theta_e"] = _finite_float(owner, "theta_e", self.theta_e)
        d["object_pixel"] = _optional_vector(self.object_pixel, 2)
        if self.object_angle is not None:
            angle = float(self.object_angle)
            d["object_angle"] = angle if math.isfinite(angle) else None
        d["stationary"] = bool(self.stationary)
        d["gripper_closed"] = bool(self.gripper_closed)
        d["gripper_open"] = bool(self.gripper_open)
        if self.gripper_closed and self.gripper_open:
            raise ValueError(f"{owner}: gripper_closed and gripper_open cannot both be True")
        if self.stationary_periods is not None:
            d["stationary_periods"] = _count(owner, "stationary_periods", self.stationary_periods, 0)


@fast_frozen_init
@dataclass(frozen=True)
class Transition:
    """One switch: in period `period` (0-based index of the `step` call) from -> to, and why."""

    period: int
    from_state: TaskState
    to_state: TaskState
    reason: str


@fast_frozen_init
@dataclass(frozen=True, eq=False)
class TaskInternals:
    """Everything behind one command, for recording (never NaN; None where not applicable).

    `law`: "ibvs", "pbvs" (every f2 motion, vertical ones included) or "none" (terminal states);
    `reactive`: the eqs. 8-10 record (errors, speeds, velocities, desired pose) or None;
    `target`: X_t [m] of an f2 motion (None for IBVS and terminal states); `target_yaw` [rad] the
    yaw the wrist is driven to (None when unknown: IBVS of a cube, terminal states);
    `stationary_count` consecutive stationary periods; `periods_in_state` periods spent in
    `state` including this one; `lost_periods` consecutive periods ALIGN_OBJECT has missed the
    object; `object_seen` whether this observation had the object (and, for a cube, its angle).
    """

    state: TaskState
    law: Literal["ibvs", "pbvs", "none"]
    reactive: ReactiveStep | None
    target: np.ndarray | None
    target_yaw: float | None
    stationary_count: int
    periods_in_state: int
    lost_periods: int
    object_seen: bool


@fast_frozen_init
@dataclass(frozen=True, eq=False)
class TaskCommand:
    """The output of one period: desired pose (eq. 10), gripper command, state, internals.

    `transition` is the switch made in this period, if any (also appended to the history).
    """

    pose: DesiredPose
    gripper: GripperCommand
    state: TaskState
    internals: TaskInternals
    transition: Transition | None = None


@fast_frozen_init
@dataclass(frozen=True)
class LawStep:
    """A state's law for one period: the command, its reactive record and whether the subtask is finished."""

    law: Literal["ibvs", "pbvs", "none"]
    step: ReactiveStep | None
    pose: DesiredPose
    target: np.ndarray | None
    target_yaw: float | None
    finished: bool
    status: str  # the subtask's progress in words and numbers, for reasons
    failure: str | None = None
    object_seen: bool = False


def _mm(x: float) -> str:
    return f"{x * 1e3:.1f} mm"


def _deg(x: float) -> str:
    return f"{math.degrees(x):.1f} deg"


def _cmp(value: float, limit: float) -> str:
    return "<=" if value <= limit else ">"


@dataclass(frozen=True)
class _StatusTexts:
    """The parts of the laws' status that are the same every period: formatted once per task and config."""

    task: PickPlaceTask
    config: PickPlaceConfig
    position_tolerance: str
    depth_tolerance: str
    above_object: str
    above_hole: str

    @classmethod
    def of(cls, task: PickPlaceTask, config: PickPlaceConfig) -> _StatusTexts:
        """The texts of `task` under `config` (the same f-strings the laws would format every period)."""
        (ox, oy), (hx, hy) = task.object_xy, task.hole_xy
        return cls(task, config, _mm(config.position_tolerance), _mm(config.depth_tolerance),
                   f"above the object's overhead estimate ({ox:.3f}, {oy:.3f}) m",
                   f"above the hole ({hx:.3f}, {hy:.3f}) m")


def _texts(m: PickPlaceStateMachine) -> _StatusTexts:
    """The machine's constant status texts, made again if its task or config was replaced."""
    texts = m._texts
    if texts is None or texts.task is not m.task or texts.config is not m.config:
        texts = m._texts = _StatusTexts.of(m.task, m.config)
    return texts


# -- the laws of the states: (machine, obs, Ts) -> LawStep, command and finished together -------------


def _pbvs(m: PickPlaceStateMachine, obs: TaskObservation, ts: float, target: np.ndarray, yaw: float,
          period: float) -> ReactiveStep:
    """One PBVS period: f2 on e_w to `target`, f3 on the yaw error to `yaw` (modulo `period`).

    `pbvs_step` on floats: the laws' targets are new float64 arrays (checked here as pbvs_step checks them),
    the observation's x_e a checked, read-only (3,) float64 array (TaskObservation), whose floats are
    what pbvs_step's check would return."""
    cfg = m.config
    return _pbvs_step_floats(_checked_floats("x_t", np.asarray(target, dtype=float), (3,)), obs.x_e.tolist(), yaw,
                             obs.theta_e, cfg.f2, cfg.f3, ts, period)


def _pbvs_law(step: ReactiveStep, target: np.ndarray, yaw: float, finished: bool, status: str) -> LawStep:
    return LawStep("pbvs", step, step.desired, target, yaw, finished=finished, status=status)


def _move_to(m: PickPlaceStateMachine, obs: TaskObservation, ts: float, target: np.ndarray, yaw: float,
             period: float, where: str) -> LawStep:
    """PBVS to `target` at `yaw`; finished when |e_w| <= position_tolerance."""
    step = _pbvs(m, obs, ts, target, yaw, period)
    e, tol = step.position_error_norm, m.config.position_tolerance
    return _pbvs_law(step, target, yaw, e <= tol,
                     f"position error {_mm(e)} {_cmp(e, tol)} {_texts(m).position_tolerance} {where}")


def _vertical(m: PickPlaceStateMachine, obs: TaskObservation, ts: float, z: float) -> tuple[np.ndarray, ReactiveStep]:
    """f2 straight to height `z`, keeping the x, y and yaw latched when the state began: (X_t, step)."""
    target = np.array([m._hold_xy[0], m._hold_xy[1], z])
    return target, _pbvs(m, obs, ts, target, m._hold_yaw, NO_SYMMETRY_PERIOD)


def _depth(m: PickPlaceStateMachine, obs: TaskObservation, z: float, name: str) -> tuple[bool, str]:
    """Whether |Z_e - z| <= depth_tolerance, and the status saying so."""
    e, tol = abs(float(obs.x_e[2]) - z), m.config.depth_tolerance
    return e <= tol, f"depth error {_mm(e)} {_cmp(e, tol)} {_texts(m).depth_tolerance} at {name} {z:.3f} m"


def _vertical_to(m: PickPlaceStateMachine, obs: TaskObservation, ts: float, z: float, name: str) -> LawStep:
    """f2 straight to height `z` (named `name` in the status); finished within depth_tolerance."""
    target, step = _vertical(m, obs, ts, z)
    finished, status = _depth(m, obs, z, name)
    return _pbvs_law(step, target, m._hold_yaw, finished, status)


def _move_above_object(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """PBVS (f2) to (x_obj, y_obj, Z_move), the overhead camera's estimate, holding the yaw."""
    xy = m.task.object_xy
    target = np.array([*xy, m.config.z_move])
    return _move_to(m, obs, ts, target, m._hold_yaw, NO_SYMMETRY_PERIOD, _texts(m).above_object)


def _align_object(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """IBVS (f1, M(theta_e), eq. 8) at Z_move to X_ref; a cube also turns the wrist to its orientation
    (eq. 9, image-based line). Counts the periods without the object and fails past the tolerance."""
    cfg, cube = m.config, m.task.kind == "cube"
    eps1, eps3 = float(cfg.f1.params.epsilon), float(cfg.f3.params.epsilon)
    pixel, angle = obs.object_pixel, obs.object_angle
    seen = pixel is not None and (angle is not None or not cube)
    if cube and angle is not None:
        e_th = orientation_error_ibvs(angle, cfg.theta_ref, period=CUBE_PERIOD)
        target_yaw = None
    else:
        e_th = orientation_error_pbvs(m._hold_yaw, obs.theta_e, period=NO_SYMMETRY_PERIOD)
        target_yaw = m._hold_yaw
    omega = angular_velocity(e_th, cfg.f3)
    if pixel is not None:
        e_i = image_error(np.asarray(cfg.x_ref), pixel)
        norm = math.hypot(float(e_i[0]), float(e_i[1]))
        speed = float(cfg.f1(norm))
        v = ibvs_velocity(e_i, obs.theta_e, cfg.f1)
    else:
        e_i, norm, speed, v = np.zeros(2), 0.0, 0.0, np.zeros(3)
    x_d, theta_d = pose_update(obs.x_e, obs.theta_e, v, omega, ts)
    x_d[2] = cfg.z_move  # Remark 2: Z_d = Z_move while moving; M(theta_e) has no z row
    pose = DesiredPose.from_position(x_d, theta_d)
    step = ReactiveStep("ibvs", e_i, norm, speed, e_th, v, omega, pose)

    if not seen:
        m.lost_periods += 1
        what = "object not seen by the gripper camera" if pixel is None else "cube orientation unknown"
        status = f"{what} for {m.lost_periods} consecutive periods"
        failure = None
        if m.lost_periods > cfg.lost_object_tolerance_periods:
            failure = (f"object lost: {what} for {m.lost_periods} consecutive periods "
                       f"(tolerance {cfg.lost_object_tolerance_periods}) in ALIGN_OBJECT")
        return LawStep("ibvs", step, pose, None, target_yaw, finished=False, status=status, failure=failure,
                    object_seen=seen)
    m.lost_periods = 0
    finished = norm <= eps1
    status = f"image error {norm:.1f} px {_cmp(norm, eps1)} {eps1:.1f} px"
    if cube:
        a = abs(e_th)
        finished = finished and a <= eps3
        status += f" and orientation error {_deg(a)} {_cmp(a, eps3)} {_deg(eps3)}"
    return LawStep("ibvs", step, pose, None, target_yaw, finished=finished, status=status, object_seen=seen)


def _descend_to_pick(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """f2 straight down to Z_pick; finished there with the gripper open."""
    z = m.config.z_pick
    target, step = _vertical(m, obs, ts, z)
    at_depth, status = _depth(m, obs, z, "Z_pick")
    status += ", gripper open" if obs.gripper_open else ", gripper not open"
    return _pbvs_law(step, target, m._hold_yaw, at_depth and obs.gripper_open, status)


def _grip(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """Hold the pose at Z_pick while the gripper closes; finished when it reports closed."""
    target, step = _vertical(m, obs, ts, m.config.z_pick)
    status = "gripper closed" if obs.gripper_closed else "gripper not closed"
    return _pbvs_law(step, target, m._hold_yaw, obs.gripper_closed, status)


def _up_to_z_move(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """f2 straight up to Z_move (LIFT, RETREAT)."""
    return _vertical_to(m, obs, ts, m.config.z_move, "Z_move")


def _move_to_hole(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """PBVS (f2) to (x_hole, y_hole, Z_move); a cube also turns to theta_s (eq. 9, position-based line)."""
    task = m.task
    target = np.array([*task.hole_xy, m.config.z_move])
    where = _texts(m).above_hole
    if task.kind == "cube":
        return _move_to(m, obs, ts, target, float(task.hole_theta), CUBE_PERIOD, where)  # type: ignore[arg-type]
    return _move_to(m, obs, ts, target, m._hold_yaw, NO_SYMMETRY_PERIOD, where)


def _align_with_hole(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """Wrist to theta_s within epsilon of f3 (mod 90 deg), holding the position above the hole."""
    cfg, task = m.config, m.task
    target = np.array([*task.hole_xy, cfg.z_move])
    theta_s = float(task.hole_theta) if task.hole_theta is not None else m._hold_yaw
    step = _pbvs(m, obs, ts, target, theta_s, CUBE_PERIOD)
    e_th, eps3 = abs(step.orientation_error), float(cfg.f3.params.epsilon)
    e_w, tol = step.position_error_norm, cfg.position_tolerance
    status = (f"orientation error {_deg(e_th)} {_cmp(e_th, eps3)} {_deg(eps3)} to the hole orientation "
              f"{_deg(theta_s)} (mod 90 deg) and position error {_mm(e_w)} {_cmp(e_w, tol)} {_mm(tol)}")
    return _pbvs_law(step, target, theta_s, e_th <= eps3 and e_w <= tol, status)


def _descend_to_place(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """f2 straight to Z_place_ball or Z_place_cube."""
    kind = m.task.kind
    name = "Z_place_cube" if kind == "cube" else "Z_place_ball"
    return _vertical_to(m, obs, ts, m.config.z_place(kind), name)


def _release(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """Hold the pose at the release height while the gripper opens; finished when it reports open."""
    target, step = _vertical(m, obs, ts, m.config.z_place(m.task.kind))
    status = "gripper open" if obs.gripper_open else "gripper not open"
    return _pbvs_law(step, target, m._hold_yaw, obs.gripper_open, status)


def _hold(m: PickPlaceStateMachine, obs: TaskObservation, ts: float) -> LawStep:
    """Terminal: command the current pose, no reactive law."""
    pose = DesiredPose.from_position(obs.x_e, obs.theta_e)
    return LawStep("none", None, pose, None, None, finished=True, status=m.state.name)


# -- the state table --------------------------------------------------------------------------------

StateLaw = Callable[["PickPlaceStateMachine", TaskObservation, float], LawStep]
"""A state's law for one period: (machine, observation, Ts) -> command and whether the subtask is finished."""


@dataclass(frozen=True)
class StateRow:
    """One state of the pick-and-place, whole: where it goes next, what the gripper does, its law.

    `next` is the state that follows in the sequence (None for DONE and FAILED); `gripper` the
    command sent every period of the state; `law` computes each period's command and whether the
    subtask is finished, with its status in words and numbers; `applies_to` the object kinds the
    state is for: a task of another kind passes over the row, and the switch's reason says so
    with `skip_reason`.
    """

    state: TaskState
    next: TaskState | None
    gripper: GripperCommand
    law: StateLaw
    applies_to: tuple[ObjectKind, ...] = ("sphere", "cube")
    skip_reason: str = ""


_S = TaskState
PICK_PLACE_STATES: tuple[StateRow, ...] = (
    StateRow(_S.MOVE_ABOVE_OBJECT, _S.ALIGN_OBJECT, "open", _move_above_object),
    StateRow(_S.ALIGN_OBJECT, _S.DESCEND_TO_PICK, "open", _align_object),
    StateRow(_S.DESCEND_TO_PICK, _S.GRIP, "open", _descend_to_pick),
    StateRow(_S.GRIP, _S.LIFT, "close", _grip),
    StateRow(_S.LIFT, _S.MOVE_TO_HOLE, "hold", _up_to_z_move),
    StateRow(_S.MOVE_TO_HOLE, _S.ALIGN_WITH_HOLE, "hold", _move_to_hole),
    StateRow(_S.ALIGN_WITH_HOLE, _S.DESCEND_TO_PLACE, "hold", _align_with_hole, applies_to=("cube",),
             skip_reason="a sphere needs no wrist alignment for its round hole"),
    StateRow(_S.DESCEND_TO_PLACE, _S.RELEASE, "hold", _descend_to_place),
    StateRow(_S.RELEASE, _S.RETREAT, "open", _release),
    StateRow(_S.RETREAT, _S.DONE, "hold", _up_to_z_move),
    StateRow(_S.DONE, None, "hold", _hold),
    StateRow(_S.FAILED, None, "hold", _hold),
)
"""The pick-and-place, one row per state, in sequence order (the machine starts at the first)."""

_ROWS: dict[TaskState, StateRow] = {row.state: row for row in PICK_PLACE_STATES}
#: the same rows by member name (a str hash is cached; an Enum's is a Python call): looked up twice a period
_ROWS_BY_NAME: dict[str, StateRow] = {row.state._name_: row for row in PICK_PLACE_STATES}


def state_row(state: TaskState) -> StateRow:
    """The row of `state` in `PICK_PLACE_STATES`."""
    if type(state) is TaskState:
        return _ROWS_BY_NAME[state._name_]
    return _ROWS[state]


def next_state(state: TaskState, kind: ObjectKind) -> tuple[TaskState, tuple[StateRow, ...]]:
    """The state after `state` for an object of `kind`: the first row along `next` that applies to
    `kind`; also the rows passed over on the way (whose `skip_reason` the switch reports)."""
    skipped: list[StateRow] = []
    nxt = state_row(state).next
    while nxt is not None:
        row = state_row(nxt)
        if kind in row.applies_to:
            return row.state, tuple(skipped)
        skipped.append(row)
        nxt = row.next
    raise ValueError(f"no state for a {kind} after {state.name}")


class PickPlaceStateMachine:
    """One pick-and-place of one object, one `step` per control period (Remarks 1-2, eqs. 8-10).

    Observable: `state`, `history` (list of `Transition`), `period` (number of periods stepped),
    `periods_in_state`, `stationary_count`, `lost_periods`, `failure_reason`.
    """

    _texts: _StatusTexts | None = None  # the laws' constant status texts (`_texts`), made at the first use

    def __init__(self, task: PickPlaceTask, config: PickPlaceConfig | None = None) -> None:
        if not isinstance(task, PickPlaceTask):
            raise ValueError(f"task must be a PickPlaceTask, got {task!r}")
        if config is None:
            config = PickPlaceConfig()
        elif not isinstance(config, PickPlaceConfig):
            raise ValueError(f"config must be a PickPlaceConfig, got {config!r}")
        self.task = task
        self.config = config
        self.state = PICK_PLACE_STATES[0].state
        self.history: list[Transition] = []
        self.period = 0
        self.periods_in_state = 0
        self.stationary_count = 0
        self.lost_periods = 0
        self.failure_reason: str | None = None
        self._started = False
        self._hold_xy = np.zeros(2)
        self._hold_yaw = 0.0

    @property
    def finished(self) -> bool:
        """True once the machine is DONE or FAILED."""
        return self.state.terminal

    # -- one period -------------------------------------------------------------------------

    def step(self, obs: TaskObservation, ts: float) -> TaskCommand:
        """Advance one control period of `ts` seconds and return the command for it."""
        if not isinstance(obs, TaskObservation):
            raise ValueError(f"obs must be a TaskObservation, got {obs!r}")
        dt = _finite_float("step", "ts", ts)
        if dt <= 0.0:
            raise ValueError(f"step.ts must be positive, got {ts!r}")
        k = self.period
        self.period += 1
        self._update_stationary(obs)
        if not self._started:
            self._started = True
            self._enter(self.state, obs)
        if self.state.terminal:
            return self._command(self._law(obs, dt))

        self.periods_in_state += 1
        law = self._law(obs, dt)
        transition: Transition | None = None
        need = self.config.stationary_periods_required
        if law.failure is not None:
            transition = self._switch(k, TaskState.FAILED, law.failure, obs)
        elif law.finished and self.stationary_count >= need:
            nxt, skipped = next_state(self.state, self.task.kind)
            reason = f"{law.status}, stationary for {self.stationary_count} periods"
            reason += "".join(f"; {row.state.name} skipped: {row.skip_reason}" for row in skipped)
            transition = self._switch(k, nxt, reason, obs)
        elif self.periods_in_state >= self.config.timeout_for(self.state):
            limit = self.config.timeout_for(self.state)
            waiting = law.status
            if law.finished:
                waiting += f", but stationary for only {self.stationary_count} of {need} periods"
            transition = self._switch(
                k, TaskState.FAILED, f"timeout: {self.state.name} not finished after {limit} periods ({waiting})", obs)

        if transition is not None:
            law = self._law(obs, dt)
            if self.state.terminal:
                return self._command(law, transition)
        if not self._finite(law.pose):
            transition = self._switch(k, TaskState.FAILED, f"internal error: non-finite desired pose in "
                                                            f"{self.state.name}", obs)
            return self._command(self._law(obs, dt), transition)
        return self._command(law, transition)

    # -- bookkeeping --------------------------------------------------------------------------

    def _law(self, obs: TaskObservation, ts: float) -> LawStep:
        """The current state's law for this period (its row's `law`)."""
        return state_row(self.state).law(self, obs, ts)

    def _update_stationary(self, obs: TaskObservation) -> None:
        if not obs.stationary:
            self.stationary_count = 0
        elif obs.stationary_periods is not None:
            self.stationary_count = obs.stationary_periods
        else:
            self.stationary_count += 1

    def _enter(self, state: TaskState, obs: TaskObservation) -> None:
        """Latch what a state holds on to: the tool's x, y and yaw when it begins."""
        self.periods_in_state = 0
        if not state.terminal:
            self.lost_periods = 0
        self._hold_xy = np.array(obs.x_e[:2], dtype=float)
        self._hold_yaw = float(obs.theta_e)

    def _switch(self, k: int, to: TaskState, reason: str, obs: TaskObservation) -> Transition:
        transition = Transition(period=k, from_state=self.state, to_state=to, reason=reason)
        self.history.append(transition)
        self.state = to
        if to is TaskState.FAILED:
            self.failure_reason = reason
        self._enter(to, obs)
        return transition

    @staticmethod
    def _finite(pose: DesiredPose) -> bool:
        return all(map(math.isfinite, (pose.x, pose.y, pose.z, pose.yaw, pose.pitch)))  # of as_vector()

    def _command(self, law: LawStep, transition: Transition | None = None) -> TaskCommand:
        """The period's command: the law's pose, the state's gripper command, the internals."""
        target = None if law.target is None else np.array(law.target, dtype=float)
        internals = TaskInternals(state=self.state, law=law.law, reactive=law.step, target=target,
                                  target_yaw=law.target_yaw, stationary_count=self.stationary_count,
                                  periods_in_state=self.periods_in_state, lost_periods=self.lost_periods,
                                  object_seen=law.object_seen)
        return TaskCommand(pose=law.pose, gripper=state_row(self.state).gripper, state=self.state,
                           internals=internals, transition=transition)
