"""`hil conformance`: check that a device implements its protocol (it never moves the device)."""

from __future__ import annotations

import sys
from typing import Any

from hil.cli import arguments


def add_parser(sub: Any) -> None:
    """Register `hil conformance`."""
    conformance = sub.add_parser("conformance", help="check that a device implements its protocol (never moves it)")
    conformance.add_argument("device_kind", choices=["pulse-card", "dynamixel", "can"],
                             help="which protocol to check (dynamixel: Protocol 2.0 servos, never energised; can: "
                                  "CANopen CiA 402 drives, never enabled)")
    conformance.add_argument("device", help="serial device or pyserial URL, e.g. /dev/ttyUSB0; can: <interface>:"
                                            "<channel>, e.g. socketcan:can0 or socketcand:127.0.0.1:29536/can0")
    conformance.add_argument("--json", action="store_true", help="one JSON object per check")
    conformance.add_argument("--reply-timeout", type=arguments.reply_timeout, default=0.05, metavar="S",
                             help="seconds to await each reply (0.05)")
    rates = sorted(set(arguments.PULSE_CARD_BAUDRATES) | set(arguments.DYNAMIXEL_BAUDRATES))
    listed = {kind: ", ".join(map(str, r)) for kind, r in (("pulse card", arguments.PULSE_CARD_BAUDRATES),
                                                           ("dynamixel", arguments.DYNAMIXEL_BAUDRATES))}
    conformance.add_argument("--baudrate", type=int, default=1_000_000, choices=rates, metavar="BAUD",
                             help="serial rate (1000000): " + "; ".join(f"{k} {v}" for k, v in listed.items()))
    conformance.add_argument("--ids", type=arguments.servo_ids, metavar="IDS",
                             help="dynamixel: servos to check, e.g. 1-6 (default: whoever answers a broadcast PING)")
    conformance.add_argument("--nodes", type=arguments.node_ids, metavar="IDS",
                             help="can: node IDs to check, e.g. 1-6 (default: whoever boots after NMT reset "
                                  "communication)")
    conformance.add_argument("--bitrate", type=int, default=1_000_000, metavar="BIT/S",
                             help="can: bus bit rate where the interface sets one (1000000)")
    conformance.set_defaults(func=_conformance)


def _conformance(args: Any) -> int:
    if args.device_kind == "can":
        from hil.tools.can_conformance import run_can_conformance

        return run_can_conformance(args.device, args.nodes, args.json, bitrate=args.bitrate)
    dynamixel = args.device_kind == "dynamixel"
    allowed = arguments.DYNAMIXEL_BAUDRATES if dynamixel else arguments.PULSE_CARD_BAUDRATES
    if args.baudrate not in allowed:
        print(f"hil conformance: error: --baudrate {args.baudrate} is not a {args.device_kind} rate; "
              f"choose from {', '.join(map(str, allowed))}", file=sys.stderr)
        return 2
    if dynamixel:
        from hil.tools.dynamixel import run_dynamixel_conformance

        return run_dynamixel_conformance(args.device, args.baudrate, args.ids, args.json)
    from hil.tools.pulse_card_conformance import run_cli

    return run_cli(args.device_kind, args.device, args.reply_timeout, args.json, args.baudrate)
