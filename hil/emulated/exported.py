"""An emulated arm's device, reachable from another process.

A pty-served arm (the pulse card, the Dynamixel bus) already is: its device path opens from any
process. An arm on python-can's `virtual` bus (the CiA 402 drives) is in-process only, so its
channel is served over TCP by a socketcand server and the device string becomes
`socketcand:127.0.0.1:PORT/can0`, which python-can's socketcand client opens. The twin and
`hil emulate can` both go through here; the transport decides, not the device kind.
"""

from __future__ import annotations

from collections.abc import Callable

from sim_backends.emulated_arm import EmulatedArm

#: the bus name under which a virtual channel is served
BUS_NAME = "can0"


def export_device(arm: EmulatedArm, port: int = 0) -> tuple[str, Callable[[], None]]:
    """(the device string another process opens, the function that stops serving it) of a started arm."""
    interface, _, channel = arm.device.partition(":")
    if interface != "virtual" or not channel:
        return arm.device, lambda: None
    from sim_backends.socketcand_server import SocketcandServer

    server = SocketcandServer({BUS_NAME: channel}, port=port).start()
    return server.device(BUS_NAME), server.stop
