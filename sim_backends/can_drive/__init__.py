"""Emulated CiA 402 servo drives (CANopen) on python-can's virtual bus: the far end of the CAN arm.

A canopen master (``canopen.Network`` on ``can.Bus(interface="virtual", channel=...)``, or the
bench's CAN arm driver) talks to them unchanged; docs/can_arm_profile.md is what they implement.
`CanDriveBus` serves drives described by `DriveSpec`s; `EmulatedCanArm` builds one from a bench
file's [driver] table; `drive_object_dictionary` is a drive's object dictionary, for a master too.
"""

from sim_backends.can_drive.arm import DigitalOutputGripper, DriveMechanics, EmulatedCanArm, GripperDrive
from sim_backends.can_drive.bus import CAN_ERR_BUSOFF, BusCounters, CanDriveBus
from sim_backends.can_drive.drive import DriveCounters, DriveSpec, EmulatedDrive
from sim_backends.can_drive.faults import DRIVE_FAULTS, CanFaultPlan, DriveFault
from sim_backends.can_drive.objects import HOST_NODE_ID, drive_object_dictionary

__all__ = [
    "CAN_ERR_BUSOFF",
    "DRIVE_FAULTS",
    "HOST_NODE_ID",
    "BusCounters",
    "CanDriveBus",
    "CanFaultPlan",
    "DigitalOutputGripper",
    "DriveCounters",
    "DriveFault",
    "DriveMechanics",
    "DriveSpec",
    "EmulatedCanArm",
    "EmulatedDrive",
    "GripperDrive",
    "drive_object_dictionary",
]
