"""Arm drivers: one contract (ArmDriver), drivers chosen by name (make_driver)."""

from drivers.base import ArmDriver, JointSpec, JointState, Lifecycle
from drivers.errors import (
    BenchFault,
    ConfigError,
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    DriverError,
    LifecycleError,
    NoGripper,
    ProtocolError,
    TargetOutOfLimits,
)
from drivers.registry import available_drivers, make_driver

__all__ = [
    "ArmDriver",
    "BenchFault",
    "ConfigError",
    "DeviceDisconnected",
    "DeviceFault",
    "DeviceTimeout",
    "DriverError",
    "JointSpec",
    "JointState",
    "Lifecycle",
    "LifecycleError",
    "NoGripper",
    "ProtocolError",
    "TargetOutOfLimits",
    "available_drivers",
    "make_driver",
]
