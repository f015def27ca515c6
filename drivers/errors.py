"""Errors raised by arm drivers: each names the device and the cause."""

from __future__ import annotations


class DriverError(Exception):
    """A driver-level failure; `device` names the port or bus, `cause` says what went wrong."""

    def __init__(self, device: str, cause: str) -> None:
        super().__init__(f"{device}: {cause}")
        self.device = device
        self.cause = cause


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
