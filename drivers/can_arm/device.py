"""The CAN arm's device strings (docs/can_arm_profile.md section 1): `<interface>:<channel>` -> a python-can bus.

    virtual:NAME                  a python-can virtual channel of this process
    socketcan:can0                a Linux SocketCAN interface (bit rate set by `ip link`, not here)
    pcan:PCAN_USBBUS1             PEAK
    slcan:/dev/ttyACM0            a serial-line CAN adapter
    kvaser:0                      Kvaser channel 0
    socketcand:HOST:PORT/CHANNEL  a socketcand server (python-can's `socketcand` client), e.g.
                                  socketcand:127.0.0.1:29536/can0

Any other python-can interface name works the same way (`<interface>:<channel>`). The bit rate
goes to the interfaces that take one; `virtual`, `socketcan` and `socketcand` have none.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

import can
from can.interfaces import VALID_INTERFACES

from drivers.errors import ConfigError, DeviceDisconnected

#: interfaces whose bit rate is not ours to set
NO_BITRATE = frozenset({"virtual", "socketcan", "socketcand", "udp_multicast"})
_CONNECT_TIMEOUT_S = 2.0


@dataclass(frozen=True)
class CanDevice:
    """A parsed device string: the python-can interface and its `can.Bus` keyword arguments."""

    interface: str
    channel: str
    host: str | None = None
    port: int | None = None

    def bus_kwargs(self, bitrate: int) -> dict[str, object]:
        kwargs: dict[str, object] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "socketcand":
            kwargs.update(host=self.host, port=self.port)
        elif self.interface == "kvaser" and self.channel.isdigit():
            kwargs["channel"] = int(self.channel)
        if self.interface not in NO_BITRATE:
            kwargs["bitrate"] = bitrate
        return kwargs


def parse_device(device: str) -> CanDevice:
    """`<interface>:<channel>` -> CanDevice; ConfigError (one line, names the string) if it is not one."""
    interface, sep, channel = device.partition(":")
    if not sep or not interface or not channel:
        raise ConfigError(device, "a CAN device is <interface>:<channel>, e.g. virtual:arm, socketcan:can0 or "
                                  "socketcand:127.0.0.1:29536/can0")
    if interface not in VALID_INTERFACES:
        raise ConfigError(device, f"unknown python-can interface {interface!r} (known: "
                                  f"{', '.join(sorted(VALID_INTERFACES))})")
    if interface != "socketcand":
        return CanDevice(interface, channel)
    address, slash, bus_name = channel.rpartition("/")
    host, colon, port_text = address.rpartition(":")
    host = host.strip("[]")
    if not slash or not colon or not host or not bus_name or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise ConfigError(device, "a socketcand device is socketcand:HOST:PORT/CHANNEL, e.g. "
                                  "socketcand:127.0.0.1:29536/can0")
    return CanDevice(interface, bus_name, host, int(port_text))


def open_bus(device: str, bitrate: int) -> can.BusABC:
    """Open the python-can bus `device` names at `bitrate` bit/s (where the interface takes one).

    ConfigError for a string that is no device; DeviceDisconnected when the bus cannot be opened
    (no such interface or adapter, a socketcand server that does not answer or refuses the channel).
    """
    parsed = parse_device(device)
    if parsed.interface == "socketcand":
        # python-can's client retries a refused connect for 10 s without pause: ask once first
        try:
            socket.create_connection((parsed.host, parsed.port), timeout=_CONNECT_TIMEOUT_S).close()
        except OSError as exc:
            raise DeviceDisconnected(device, f"no socketcand server at {parsed.host}:{parsed.port} "
                                             f"({exc.strerror or exc})") from None
    try:
        return can.Bus(**parsed.bus_kwargs(bitrate))  # type: ignore[arg-type]
    except (can.CanError, OSError, ValueError, ImportError, TimeoutError) as exc:
        raise DeviceDisconnected(device, f"cannot open the CAN bus ({exc})") from None
