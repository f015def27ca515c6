"""Reactive visual-servo laws of Tsai et al. 2015, eqs. 8-10: errors in, end-effector velocities out.

Image-based (IBVS): the image error e_i = X_ref - X_o [px] is turned into a planar world velocity
V = M(theta_e) e_i/|e_i| f1(|e_i|) [m/s]. Position-based (PBVS): V = e_w/|e_w| f2(|e_w|) with
e_w = X_t - X_e [m]. Orientation (eq. 9): omega = sign(e_theta) f3(|e_theta|) [rad/s]. Eq. 10
integrates one period: X_d = X_e + Ts V, theta_d = theta_e + Ts omega.

Camera convention that makes M(theta_e) right (the gripper camera looking straight down, tool
yaw theta_e): image axes x_c = (-sin th, cos th, 0), y_c = (cos th, sin th, 0), z_c = (0, 0, -1) in
the world. The columns of M are -x_c and -y_c, so an object seen at pixel offset d from X_ref
gives e_i = -d and a velocity towards the object.

A zero error gives a zero velocity (never NaN). Functions are pure; `ibvs_step` and `pbvs_step`
compose them into a `ReactiveStep` record that exposes every intermediate for recording.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from control.frozen_init import fast_frozen_init

__all__ = [
    "CUBE_PERIOD",
    "NO_SYMMETRY_PERIOD",
    "TABLE_V_THETA_REF",
    "TABLE_V_X_REF",
    "DesiredPose",
    "ReactiveStep",
    "angular_velocity",
    "ibvs_step",
    "ibvs_velocity",
    "image_error",
    "interaction_free_matrix",
    "orientation_error_ibvs",
    "orientation_error_pbvs",
    "pbvs_step",
    "pbvs_velocity",
    "pose_update",
    "wrap_to_period",
]

Speed = Callable[[float], float]
"""A reactive function: error magnitude (>= 0) -> speed (>= 0), e.g. a `ReactiveFunction`."""

CUBE_PERIOD = math.pi / 2
"""Symmetry period of a square face / cube about the vertical axis [rad]."""
NO_SYMMETRY_PERIOD = 2 * math.pi
"""Period for a shape with no rotational symmetry [rad]."""

TABLE_V_X_REF = (320.0, 320.0)
"""Reference image point X_ref of Table V [px] (as printed; not the 640x480 image centre)."""
TABLE_V_THETA_REF = 0.0
"""Reference object orientation theta_ref of Table V [rad]."""


def _vector(name: str, value: object, sizes: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    _checked_floats(name, arr, sizes)
    return arr


def _floats(name: str, value: object, sizes: tuple[int, ...]) -> list[float]:
    """`_vector`'s checks, and its numbers as floats (a reactive step computes on these: a few numbers
    cost less as floats than as arrays, and +, -, *, / round the same either way)."""
    return _checked_floats(name, np.asarray(value, dtype=float), sizes)


def _checked_floats(name: str, arr: np.ndarray, sizes: tuple[int, ...]) -> list[float]:
    if arr.ndim != 1 or arr.shape[0] not in sizes:
        want = " or ".join(f"({n},)" for n in sizes)
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    values: list[float] = arr.tolist()
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{name} must be finite, got {values}")
    return values


def _finite(name: str, value: float) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


def image_error(x_ref: np.ndarray, x_obs: np.ndarray) -> np.ndarray:
    """Image position error e_i = X_ref - X_o [px], shape (2,) (eq. 8)."""
    return _vector("x_ref", x_ref, (2,)) - _vector("x_obs", x_obs, (2,))


def interaction_free_matrix(theta_e: float) -> np.ndarray:
    """M(theta_e) of eq. 8, shape (3, 2): [[sin, -cos], [-cos, -sin], [0, 0]].

    Maps a 2-D image-plane reactive velocity to a planar world velocity for tool yaw theta_e [rad].
    Its columns are orthonormal (-x_c and -y_c of the gripper camera).
    """
    s, c = math.sin(_finite("theta_e", theta_e)), math.cos(theta_e)
    return np.array([[s, -c], [-c, -s], [0.0, 0.0]])


def _direction_times_speed(e: np.ndarray, f: Speed) -> tuple[np.ndarray, float, float]:
    """(e/|e| f(|e|), |e|, f(|e|)); the zero vector and speed 0 when |e| == 0."""
    norm = math.hypot(*e)
    if norm == 0.0:
        return np.zeros_like(e), 0.0, 0.0
    speed = float(f(norm))
    return (e / norm) * speed, norm, speed


def ibvs_velocity(e_img: np.ndarray, theta_e: float, f1: Speed) -> np.ndarray:
    """Image-based reactive velocity V = M(theta_e) e/|e| f1(|e|) [m/s], shape (3,) (eq. 8).

    `e_img` is the image error [px] (`image_error`), `theta_e` the tool yaw [rad], `f1` maps a
    pixel error magnitude to a speed [m/s]. Zero error gives the zero vector.
    """
    planar, _, _ = _direction_times_speed(_vector("e_img", e_img, (2,)), f1)
    return interaction_free_matrix(theta_e) @ planar


def pbvs_velocity(e_w: np.ndarray, f2: Speed) -> np.ndarray:
    """Position-based reactive velocity V = e/|e| f2(|e|) [m/s], same shape as `e_w` (eq. 8).

    `e_w` = X_t - X_e [m], shape (3,) or (2,) (planar). Zero error gives the zero vector.
    """
    v, _, _ = _direction_times_speed(_vector("e_w", e_w, (2, 3)), f2)
    return v


def angular_velocity(e_theta: float, f3: Speed) -> float:
    """Reactive angular velocity omega = sign(e) f3(|e|) [rad/s] (eq. 9); 0 when e == 0."""
    e = _finite("e_theta", e_theta)
    if e == 0.0:
        return 0.0
    return math.copysign(float(f3(abs(e))), e)


def wrap_to_period(angle: float, period: float) -> float:
    """The angle equivalent to `angle` modulo `period`, in (-period/2, period/2] [rad]."""
    a, t = _finite("angle", angle), _finite("period", period)
    if t <= 0.0:
        raise ValueError(f"period must be positive, got {period!r}")
    r = a - t * math.ceil(a / t - 0.5)
    if r > t / 2:
        r -= t
    elif r <= -t / 2:
        r += t
    return r


def orientation_error_ibvs(theta_c: float, theta_ref: float, *, period: float) -> float:
    """Image-based orientation error theta_c - theta_ref [rad], wrapped by the shape's symmetry.

    `theta_c` is the object's estimated orientation relative to the gripper camera, measured in the
    sense of the tool yaw (so a tool rotation by +e removes an error e); `period` is the shape's
    symmetry (`CUBE_PERIOD`, `NO_SYMMETRY_PERIOD`). Result in (-period/2, period/2].
    """
    return wrap_to_period(_finite("theta_c", theta_c) - _finite("theta_ref", theta_ref), period)


def orientation_error_pbvs(theta_s: float, theta_e: float, *, period: float) -> float:
    """Position-based orientation error theta_s - theta_e [rad] (hole minus tool yaw), wrapped.

    `period` is the shape's symmetry (`CUBE_PERIOD` for the square hole). Result in (-period/2, period/2].
    """
    return wrap_to_period(_finite("theta_s", theta_s) - _finite("theta_e", theta_e), period)


def pose_update(x_e: np.ndarray, theta_e: float, v: np.ndarray, omega: float, ts: float) -> tuple[np.ndarray, float]:
    """One period of eq. 10: X_d = X_e + Ts V [m], theta_d = theta_e + Ts omega [rad].

    `x_e` and `v` have shape (3,); `ts` is the sampling time [s] (> 0). theta_d is not wrapped.
    """
    x = _vector("x_e", x_e, (3,))
    vel = _vector("v", v, (3,))
    dt = _time_step(ts)
    return x + dt * vel, _finite("theta_e", theta_e) + dt * _finite("omega", omega)


def _time_step(ts: float) -> float:
    dt = _finite("ts", ts)
    if dt <= 0.0:
        raise ValueError(f"ts must be positive, got {ts!r}")
    return dt


@fast_frozen_init
@dataclass(frozen=True)
class DesiredPose:
    """Desired end-effector pose fed to the inverse kinematics: position [m], yaw and pitch [rad].

    Pitch is fixed at -pi/2 (tool pointing down, Assumption A1) unless given.
    """

    x: float
    y: float
    z: float
    yaw: float
    pitch: float = -math.pi / 2

    @classmethod
    def from_position(cls, x_d: np.ndarray | list[float], yaw: float, pitch: float = -math.pi / 2) -> DesiredPose:
        """From a position vector (3,) [m] and a yaw [rad]."""
        x, y, z = _floats("x_d", x_d, (3,))
        return cls(x, y, z, float(yaw), float(pitch))

    def as_vector(self) -> np.ndarray:
        """P_d = [X_d, Y_d, Z_d, theta_d, theta_p], shape (5,)."""
        return np.array([self.x, self.y, self.z, self.yaw, self.pitch], dtype=float)


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@fast_frozen_init
@dataclass(frozen=True, eq=False)
class ReactiveStep:
    """Everything one reactive step computed, for recording and plots (arrays are read-only).

    `position_error` is e_i [px] (IBVS, (2,)) or e_w [m] (PBVS, (3,)); `speed` is f1/f2 of its
    magnitude [m/s]; `orientation_error` e_theta [rad]; `velocity` V_d [m/s] (3,);
    `angular_velocity` omega_d [rad/s]; `desired` the pose after eq. 10.
    """

    mode: Literal["ibvs", "pbvs"]
    position_error: np.ndarray
    position_error_norm: float
    speed: float
    orientation_error: float
    velocity: np.ndarray
    angular_velocity: float
    desired: DesiredPose

    def __post_init__(self) -> None:
        d = self.__dict__  # the fields' own entries: what object.__setattr__ would write
        d["position_error"] = _frozen(self.position_error)
        d["velocity"] = _frozen(self.velocity)


def ibvs_step(x_ref: np.ndarray, x_obs: np.ndarray, theta_c: float, theta_ref: float, x_e: np.ndarray,
              theta_e: float, f1: Speed, f3: Speed, ts: float, *, period: float,
              pitch: float = -math.pi / 2) -> ReactiveStep:
    """One image-based reactive step (eqs. 8-10) from pixels and the current tool pose."""
    e_i = image_error(x_ref, x_obs)
    planar, norm, speed = _direction_times_speed(e_i, f1)
    v = interaction_free_matrix(theta_e) @ planar
    e_th = orientation_error_ibvs(theta_c, theta_ref, period=period)
    omega = angular_velocity(e_th, f3)
    x_d, theta_d = pose_update(x_e, theta_e, v, omega, ts)
    return ReactiveStep("ibvs", e_i, norm, speed, e_th, v, omega,
                        DesiredPose.from_position(x_d, theta_d, pitch))


def pbvs_step(x_t: np.ndarray, x_e: np.ndarray, theta_s: float, theta_e: float, f2: Speed, f3: Speed,
              ts: float, *, period: float, pitch: float = -math.pi / 2) -> ReactiveStep:
    """One position-based reactive step (eqs. 8-10) towards world target `x_t` (3,) [m]."""
    return _pbvs_step_floats(_floats("x_t", x_t, (3,)), _floats("x_e", x_e, (3,)), theta_s, theta_e, f2, f3, ts,
                             period, pitch)


def _pbvs_step_floats(x_t: list[float], x_e: list[float], theta_s: float, theta_e: float, f2: Speed, f3: Speed,
                      ts: float, period: float, pitch: float = -math.pi / 2) -> ReactiveStep:
    """`pbvs_step` of `x_t` and `x_e` as three finite floats each (what `_floats` returns), for a caller that
    has them checked already."""
    # the operations and checks of pbvs_velocity, pose_update and DesiredPose.from_position, on the
    # three coordinates as floats (control/scalar_math.py): one step every control period
    (t0, t1, t2), (x0, x1, x2) = x_t, x_e
    e_w = [t0 - x0, t1 - x1, t2 - x2]
    norm = math.hypot(*e_w)
    if norm == 0.0:
        v, speed = [0.0, 0.0, 0.0], 0.0
    else:
        speed = float(f2(norm))
        v = [(e_w[0] / norm) * speed, (e_w[1] / norm) * speed, (e_w[2] / norm) * speed]
    e_th = orientation_error_pbvs(theta_s, theta_e, period=period)
    omega = angular_velocity(e_th, f3)
    if not all(map(math.isfinite, v)):
        raise ValueError(f"v must be finite, got {v}")
    dt = _time_step(ts)
    x_d = [x0 + dt * v[0], x1 + dt * v[1], x2 + dt * v[2]]
    theta_d = _finite("theta_e", theta_e) + dt * _finite("omega", omega)
    if not all(map(math.isfinite, x_d)):
        raise ValueError(f"x_d must be finite, got {x_d}")
    return ReactiveStep("pbvs", e_w, norm, speed, e_th, v, omega,
                        DesiredPose(x_d[0], x_d[1], x_d[2], float(theta_d), float(pitch)))
