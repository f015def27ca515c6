"""The device string of a CAN arm -> a python-can bus (docs/can_arm_profile.md section 1).

`<interface>:<channel>`, the python-can interface name and its channel:

    virtual:NAME                  python-can's in-process virtual bus (the emulated drives)
    socketcan:can0                a SocketCAN network interface
    pcan:PCAN_USBBUS1             a PEAK adapter
    slcan:/dev/ttyACM0            a serial-line (LAWICEL) adapter; `PORT@BAUD` sets the serial rate
    kvaser:0                      a Kvaser channel number
    socketcand:HOST:PORT/CHANNEL  a socketcand server (HOST may be [IPv6]), e.g. socketcand:127.0.0.1:29536/can0

The bit rate goes to the interfaces that set one (pcan, slcan, kvaser); on the others it is the
network's (`ip link set can0 type can bitrate ...`, the socketcand server's) or meaningless (virtual).
A string that is none of these is refused with one line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import can

from drivers.errors import ConfigError, DeviceDisconnected

INTERFACES = ("virtual", "socketcan", "pcan", "slcan", "kvaser", "socketcand")
"""The python-can interfaces a CAN arm's device string may name."""
TAKES_BITRATE = frozenset({"pcan", "slcan", "kvaser"})
"""The interfaces that set the bit rate themselves."""

_FORMS = ("virtual:NAME, socketcan:can0, pcan:PCAN_USBBUS1, slcan:/dev/ttyACM0, kvaser:0 or "
          "socketcand:HOST:PORT/CHANNEL")
_PCAN_CHANNEL = re.compile(r"PCAN_[A-Z]+BUS[0-9]+")
_SOCKETCAND = re.compile(r"(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/\[\]\s]+):(?P<port>[0-9]{1,5})/(?P<channel>\S+)")


@dataclass(frozen=True)
class CanDevice:
    """A parsed device string: the python-can interface, its channel and (socketcand) server address."""

    text: str
    interface: str
    channel: str | int
    host: str | None = None
    port: int | None = None

    def bus_kwargs(self, bitrate: int) -> dict[str, Any]:
        """The keyword arguments of `can.Bus` for this device at `bitrate` [bit/s]."""
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "socketcand":
            # tcp_tune: TCP_NODELAY and TCP_QUICKACK; without them Nagle's algorithm and delayed ACKs hold
            # each period's small frames for tens of ms (22 periods/s instead of hundreds)
            kwargs.update(host=self.host, port=self.port, tcp_tune=True)
        if self.interface in TAKES_BITRATE:
            kwargs["bitrate"] = bitrate
        if self.interface in ("virtual", "socketcan"):
            kwargs["receive_own_messages"] = False
        return kwargs

    def open(self, bitrate: int) -> can.BusABC:
        """The bus, open; a missing interface library is a ConfigError, a bus that cannot be opened a
        DeviceDisconnected, both naming the device."""
        try:
            return can.Bus(**self.bus_kwargs(bitrate))
        except can.CanInterfaceNotImplementedError as exc:
            raise ConfigError(self.text, f"python-can cannot use interface {self.interface!r} here: {exc}") from None
        except (can.CanError, OSError, ValueError, TimeoutError) as exc:
            raise DeviceDisconnected(self.text, f"cannot open the CAN bus: {exc}") from None


def parse_device(device: str) -> CanDevice:
    """The `CanDevice` of a device string; anything else is a ConfigError naming it (one line)."""
    interface, sep, channel = device.partition(":") if isinstance(device, str) else ("", "", "")
    if not sep or interface not in INTERFACES:
        raise ConfigError(str(device), f"not a CAN device: expected <interface>:<channel>, one of {_FORMS}")
    if not channel or channel != channel.strip():
        raise ConfigError(device, f"{interface}: expected a channel after '{interface}:' without spaces, "
                          f"got {channel!r}")
    if interface == "socketcan" and (len(channel) > 15 or "/" in channel or ":" in channel):
        raise ConfigError(device, f"socketcan: expected a network interface name such as can0, got {channel!r}")
    if interface == "pcan" and not _PCAN_CHANNEL.fullmatch(channel):
        raise ConfigError(device, f"pcan: expected a PCAN channel such as PCAN_USBBUS1, got {channel!r}")
    if interface == "kvaser":
        if not channel.isdecimal():
            raise ConfigError(device, f"kvaser: expected a channel number such as 0, got {channel!r}")
        return CanDevice(device, interface, int(channel))
    if interface == "socketcand":
        match = _SOCKETCAND.fullmatch(channel)
        if match is None:
            raise ConfigError(device, f"socketcand: expected HOST:PORT/CHANNEL such as 127.0.0.1:29536/can0, "
                              f"got {channel!r}")
        port = int(match["port"])
        if not 1 <= port <= 65535:
            raise ConfigError(device, f"socketcand: expected a TCP port 1..65535, got {port}")
        return CanDevice(device, interface, match["channel"], host=match["host"].strip("[]"), port=port)
    return CanDevice(device, interface, channel)


__all__ = ["INTERFACES", "TAKES_BITRATE", "CanDevice", "parse_device"]
