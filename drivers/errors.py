"""Errors that stop a run, each naming the device and the cause; the drivers' own below them.

`BenchFault` is the one family: a driver (`DriverError`), a camera (`drivers.cameras.CameraError`)
and the bench's safety supervisor (`hil.run.supervisor.SafetyStop`) all raise one, so the run has
a single except arm that records `(device, cause)` and stops the arm. It lives here, in the lowest
layer that raises one.
"""

from __future__ import annotations


class BenchFault(Exception):
    """Something that ends a run: `device` names what failed (a port, a bus, `camera/gripper`,
    `supervisor/joint_limits`), `cause` says why, with numbers."""

    def __init__(self, device: str, cause: str, message: str | None = None) -> None:
        super().__init__(message if message is not None else f"{device}: {cause}")
        self.device = device
        self.cause = cause


class DriverError(BenchFault):
    """A driver-level failure; `device` names the port or bus, `cause` says what went wrong."""

    def __init__(self, device: str, cause: str) -> None:
        super().__init__(device, cause)


class LifecycleError(DriverError):
    """An operation was asked for in a lifecycle state that does not allow it."""


class ConfigError(DriverError):
    """A driver configuration entry is missing a key or holds a bad value."""


class TargetOutOfLimits(DriverError):
    """A joint target lies outside the joint's limits; nothing was sent."""


class NoGripper(DriverError):
    """A gripper target was given to an arm that has no gripper; nothing was sent."""


class ProtocolError(DriverError):
    """The device answered with something the protocol does not allow, or refused (NAK)."""


class DeviceTimeout(DriverError):
    """The device did not answer within the retry budget."""


class DeviceDisconnected(DriverError):
    """The transport went away (cable pulled, emulator closed, port vanished)."""


class DeviceFault(DriverError):
    """The device latched a fault (watchdog, stall, limit, e-stop, driver)."""

    def __init__(self, device: str, cause: str, faults: tuple[str, ...]) -> None:
        super().__init__(device, cause)
        self.faults = faults
