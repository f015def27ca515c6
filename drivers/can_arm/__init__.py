"""The CAN arm driver: the CANopen master of N CiA 402 drives (docs/can_arm_profile.md)."""

from drivers.can_arm.config import CanArmConfig, DriveGripper, DriveJoint, OutputGripper
from drivers.can_arm.device import CanDevice, parse_device
from drivers.can_arm.driver import CanArmDriver, CanCounters

__all__ = ["CanArmConfig", "CanArmDriver", "CanCounters", "CanDevice", "DriveGripper", "DriveJoint",
           "OutputGripper", "parse_device"]
