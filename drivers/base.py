"""The one contract every arm driver implements.

A driver owns a transport (a serial port or a CAN bus) and the device units behind it
(steps, ticks, counts). Above this contract everything is SI: radians, rad/s, seconds; a
gripper's jaw is a dimensionless closure, 0.0 fully open .. 1.0 fully closed.
The lifecycle follows ros2_control's hardware components:

    UNCONFIGURED --open()--> UNCONFIGURED (connected) --configure()--> INACTIVE
    INACTIVE --enable()--> ACTIVE --disable()--> INACTIVE --close()--> CLOSED

Any transport or device failure moves the driver to ERROR; `recover()` clears a
device fault and returns to INACTIVE. Controllers never see a driver: the bench calls
`write()` then `read()` once per control period.
"""

from __future__ import annotations

import enum
import math
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence, Set
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from drivers.errors import DeviceFault, DriverError, LifecycleError, NoGripper, TargetOutOfLimits
from drivers.link_health import LinkHealth


class Lifecycle(enum.Enum):
    """Lifecycle state of a driver."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    ERROR = "error"
    CLOSED = "closed"


@dataclass(frozen=True)
class JointSpec:
    """One joint as the driver exposes it: name, limits [rad], resolution [rad], speed [rad/s].

    `min_velocity` [rad/s] is the slowest speed the joint moves at (a stepper's start rate: slower
    commands are truncated to zero); 0 when only the resolution quantises.
    """

    name: str
    lower: float
    upper: float
    resolution: float
    max_velocity: float
    min_velocity: float = 0.0

    def slowest_speed(self, period: float) -> float:
        """The slowest joint speed [rad/s] a command over `period` [s] moves at: the start rate, or
        one resolution step per period, whichever is faster."""
        return max(self.min_velocity, self.resolution / period)

    def contains(self, angle: float) -> bool:
        """True when `angle` lies within the limits (inclusive)."""
        return self.lower <= angle <= self.upper


@dataclass(frozen=True)
class JointState:
    """Measured state of all joints at one instant.

    `stamp` is the device clock in seconds (the card's clock for the pulse card),
    `host_time` the host's monotonic clock when the state arrived. `faults` holds the names
    of latched device faults (empty when healthy); `residual` is the part of the last
    target that the joint resolution could not represent [rad]. `gripper` is the measured jaw
    closure (0.0 fully open .. 1.0 fully closed, dimensionless), None when the arm has no gripper.
    `planned` [rad] is where the joints will be once the motion the device has already accepted
    is done: a device that queues segments (a real-time pulse card) runs a period or two ahead
    of `positions`, and a controller that adds its next step to `positions` instead would
    command part of the same motion twice and crawl. A device without a queue leaves it empty
    and it equals `positions`.
    """

    stamp: float
    host_time: float
    positions: np.ndarray
    velocities: np.ndarray
    faults: tuple[str, ...] = ()
    residual: np.ndarray = field(default_factory=lambda: np.zeros(0))
    flags: tuple[str, ...] = ()
    gripper: float | None = None
    planned: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.planned.size == 0:
            object.__setattr__(self, "planned", self.positions)


_T = TypeVar("_T")
_ACTIVE = frozenset({Lifecycle.ACTIVE})
_READABLE = frozenset({Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.ERROR})
_FLOATS = frozenset({float, np.float64})
"""The gripper target types `write` checks in line (`_check_gripper` takes every other)."""


def _finite_bounds(lower: float, upper: float) -> tuple[float, float]:
    """Joint limits for one comparison that is `math.isfinite(value) and lower <= value <= upper` for every float
    value: an infinite end becomes the largest finite float, so an infinite target fails it as NaN does, and a
    finite target is inside the new ends exactly when it is inside the old ones."""
    return (-sys.float_info.max if lower == -math.inf else lower, sys.float_info.max if upper == math.inf else upper)


class ArmDriver(ABC):
    """Base of every arm driver: lifecycle bookkeeping around the device hooks.

    Subclasses implement the `_on_*` hooks and `_write`/`_read`; this class checks the
    lifecycle, validates targets against the joint limits (and a gripper target against [0, 1]),
    and moves to ERROR when a hook raises a DriverError, so every driver behaves the same way at
    the contract. A driver with a gripper overrides `has_gripper`.
    """

    def __init__(self, device: str, joints: Sequence[JointSpec]) -> None:
        self.device = device
        self._joints = tuple(joints)
        self._target_shape = (len(self._joints),)
        # the joint limits as `write` compares them, once: `_finite_bounds`
        self._bounds = [_finite_bounds(j.lower, j.upper) for j in self._joints]
        self._state = Lifecycle.UNCONFIGURED
        self._connected = False
        self.last_error: DriverError | None = None
        #: the per-period exchange's retries and late periods (a driver sets `link.budget` from its config)
        self.link = LinkHealth(device)

    # --- description -------------------------------------------------------------------
    @property
    def joints(self) -> tuple[JointSpec, ...]:
        """The joints, in command order."""
        return self._joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names, in command order."""
        return tuple(j.name for j in self._joints)

    @property
    def has_gripper(self) -> bool:
        """True when the arm has a gripper that `write(..., gripper=)` commands and `read()` reports."""
        return False

    @property
    def state(self) -> Lifecycle:
        """Current lifecycle state."""
        return self._state

    def describe(self) -> dict[str, Any]:
        """Identity of the driver and device, for logs and recordings."""
        return {"driver": type(self).__name__, "device": self.device}

    def link_stats(self) -> dict[str, int]:
        """The per-period exchange's retries, late periods and longest late streak (`drivers.link_health`)."""
        return self.link.stats()

    def take_link_events(self) -> list[str]:
        """One line per late period since the last call, for the run's /events."""
        return self.link.take_events()

    # --- lifecycle ---------------------------------------------------------------------
    def open(self) -> None:
        """Open the transport and identify the device (stays UNCONFIGURED)."""
        self._require({Lifecycle.UNCONFIGURED}, "open")
        if not self._connected:
            self._guarded(self._on_open)
            self._connected = True

    def configure(self) -> None:
        """Send the joint configuration; afterwards state is readable (INACTIVE)."""
        self._require({Lifecycle.UNCONFIGURED}, "configure")
        if not self._connected:
            self.open()
        self._guarded(self._on_configure)
        self._state = Lifecycle.INACTIVE

    def enable(self) -> None:
        """Energise the joints; afterwards `write` applies commands (ACTIVE)."""
        self._require({Lifecycle.INACTIVE}, "enable")
        self._guarded(self._on_enable)
        self._state = Lifecycle.ACTIVE

    def disable(self) -> None:
        """Stop applying commands and de-energise (INACTIVE)."""
        self._require({Lifecycle.ACTIVE}, "disable")
        self._guarded(self._on_disable)
        self._state = Lifecycle.INACTIVE

    def stop(self) -> None:
        """Controlled stop: bring the joints to rest, then disable (INACTIVE)."""
        self._require({Lifecycle.ACTIVE}, "stop")
        self._guarded(self._on_stop)
        self._state = Lifecycle.INACTIVE

    def emergency_stop(self) -> None:
        """Cut motion at once, in any state; never raises. Leaves the driver in ERROR."""
        if self._connected:
            try:
                self._on_emergency_stop()
            except Exception as exc:  # an e-stop must not fail
                self.last_error = DriverError(self.device, f"emergency stop not confirmed: {exc}")
        if self._state is not Lifecycle.CLOSED:
            self._state = Lifecycle.ERROR

    def recover(self) -> None:
        """Clear a latched device fault after an error; returns to INACTIVE."""
        self._require({Lifecycle.ERROR}, "recover")
        self._guarded(self._on_recover)
        self.link.on_time()
        self._state = Lifecycle.INACTIVE

    def close(self) -> None:
        """Release the transport, in any state; idempotent (CLOSED)."""
        if self._state is Lifecycle.CLOSED:
            return
        try:
            if self._connected:
                self._on_close()
        finally:
            self._connected = False
            self._state = Lifecycle.CLOSED

    def __enter__(self) -> ArmDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- per period --------------------------------------------------------------------
    def write(self, targets: Sequence[float] | np.ndarray, period: float, gripper: float | None = None) -> None:
        """Command joint position targets [rad] to be reached over the next `period` [s].

        `gripper` is the jaw closure target (0.0 open .. 1.0 closed); None keeps the last one. A
        refused target (TargetOutOfLimits, NoGripper) sends nothing and leaves the state unchanged.
        """
        if self._state is not Lifecycle.ACTIVE:
            self._require(_ACTIVE, "write")
        q = np.asarray(targets, dtype=float)
        if q.shape != self._target_shape:
            raise TargetOutOfLimits(
                self.device, f"expected {len(self._joints)} joint targets, got shape {q.shape}"
            )
        if not 0.0 < period < math.inf:  # `math.isfinite(period) and period > 0`: NaN and inf fail it too
            raise TargetOutOfLimits(self.device, f"period must be a positive number of seconds, got {period}")
        for value, (lower, upper) in zip(q.tolist(), self._bounds, strict=True):  # Python floats: cheaper to compare
            if not lower <= value <= upper:  # `math.isfinite(value) and joint.contains(value)` (`_finite_bounds`)
                self._refuse_targets(q)
        if gripper is None:
            closure = None
        elif type(gripper) in _FLOATS and 0.0 <= gripper <= 1.0 and self.has_gripper:
            closure = float(gripper)  # what `_check_gripper` makes of a float in range, without its checks' calls
        else:
            closure = self._check_gripper(gripper)
        try:  # `_guarded`, in line: this is every period's
            self._write(q, period, closure)
        except DriverError as exc:
            self._on_driver_error(exc)
            raise

    def _refuse_targets(self, q: np.ndarray) -> None:
        """Raise TargetOutOfLimits for the first joint target that is not finite or outside its joint's limits."""
        for joint, value in zip(self._joints, q.tolist(), strict=True):
            if not (math.isfinite(value) and joint.lower <= value <= joint.upper):  # `joint.contains`, in line
                raise TargetOutOfLimits(
                    self.device,
                    f"target {value:.6g} rad for joint {joint.name} outside "
                    f"[{joint.lower:.6g}, {joint.upper:.6g}]",
                )

    def _check_gripper(self, gripper: float | None) -> float | None:
        """The gripper target as a float in [0, 1], or None; raises before anything is sent."""
        if gripper is None:
            return None
        if not self.has_gripper:
            raise NoGripper(self.device, f"gripper target {gripper!r} given, but this arm has no gripper")
        if isinstance(gripper, bool) or not isinstance(gripper, int | float | np.number):
            raise TargetOutOfLimits(self.device, f"gripper target must be a number in [0, 1], got {gripper!r}")
        value = float(gripper)
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise TargetOutOfLimits(self.device, f"gripper target {value:.6g} outside [0, 1] (0 open, 1 closed)")
        return value

    def read(self) -> JointState:
        """Measured joint state (after the last write, or a fresh poll)."""
        if self._state is not Lifecycle.ACTIVE and self._state not in _READABLE:  # ACTIVE first: no Enum hash
            self._require(_READABLE, "read")
        try:  # `_guarded`, in line
            joint_state = self._read()
        except DriverError as exc:
            self._on_driver_error(exc)
            raise
        if joint_state.faults and self._state is not Lifecycle.ERROR:
            # A latched device fault is reported, not raised: the caller gets the data and
            # finds the driver in ERROR with the cause in last_error.
            self.last_error = DeviceFault(
                self.device, f"device fault {', '.join(joint_state.faults)}", joint_state.faults
            )
            self._state = Lifecycle.ERROR
        return joint_state

    # --- helpers -----------------------------------------------------------------------
    def _require(self, allowed: Set[Lifecycle], action: str) -> None:
        if self._state not in allowed:
            names = ", ".join(sorted(s.value for s in allowed))
            raise LifecycleError(
                self.device, f"cannot {action} in state {self._state.value} (needs {names})"
            )

    def _guarded(self, hook: Callable[[], _T]) -> _T:
        try:
            return hook()
        except DriverError as exc:
            self._on_driver_error(exc)
            raise

    def _on_driver_error(self, exc: DriverError) -> None:
        """What a hook's DriverError does to the driver: the last error, and ERROR (a refused target aside)."""
        self.last_error = exc
        if self._state is not Lifecycle.CLOSED and not isinstance(exc, TargetOutOfLimits):
            self._state = Lifecycle.ERROR

    # --- device hooks ------------------------------------------------------------------
    @abstractmethod
    def _on_open(self) -> None: ...

    @abstractmethod
    def _on_configure(self) -> None: ...

    @abstractmethod
    def _on_enable(self) -> None: ...

    @abstractmethod
    def _on_disable(self) -> None: ...

    @abstractmethod
    def _on_stop(self) -> None: ...

    @abstractmethod
    def _on_emergency_stop(self) -> None: ...

    @abstractmethod
    def _on_recover(self) -> None: ...

    @abstractmethod
    def _on_close(self) -> None: ...

    @abstractmethod
    def _write(self, targets: np.ndarray, period: float, gripper: float | None) -> None:
        """Send validated joint targets [rad] and a gripper closure target (None: keep the last)."""

    @abstractmethod
    def _read(self) -> JointState: ...
