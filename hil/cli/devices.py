"""`hil devices`: the serial ports, cameras and CAN interfaces this machine has; a Dynamixel scan."""

from __future__ import annotations

import sys
from typing import Any

from hil.cli.arguments import DYNAMIXEL_BAUDRATES


def add_parser(sub: Any) -> None:
    """Register `hil devices`."""
    devices = sub.add_parser("devices", help="list serial ports, cameras and CAN interfaces this machine has")
    devices.add_argument("--scan-dynamixel", metavar="PORT",
                         help="find every Dynamixel servo on PORT (a broadcast PING at each common baud rate)")
    devices.add_argument("--baudrate", type=int, action="append", choices=DYNAMIXEL_BAUDRATES, metavar="BAUD",
                         help="with --scan-dynamixel: scan only this rate (repeatable; default: all common ones)")
    devices.set_defaults(func=_devices)


def _devices(args: Any) -> int:
    if args.scan_dynamixel is not None:
        from hil.tools.dynamixel import SCAN_BAUDRATES, print_scan, scan_dynamixel

        print_scan(scan_dynamixel(args.scan_dynamixel, tuple(args.baudrate or SCAN_BAUDRATES)))
        return 0
    if args.baudrate:
        print("hil devices: error: --baudrate goes with --scan-dynamixel", file=sys.stderr)
        return 2
    from hil.tools.devices import list_devices

    return list_devices()
