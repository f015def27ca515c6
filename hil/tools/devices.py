"""`hil devices`: the serial ports, CAN interfaces and cameras a physical bench could use."""

from __future__ import annotations

import glob
import os
import sys
from typing import TextIO


def video_devices(root: str = "/sys/class/video4linux") -> list[tuple[str, str]]:
    """(device path, name) of the V4L2 video devices (Linux; empty elsewhere), without opening them."""
    out = []
    for entry in sorted(glob.glob(os.path.join(root, "video*")), key=lambda e: int(e.rsplit("video", 1)[1] or 0)):
        try:
            with open(os.path.join(entry, "name"), encoding="utf-8", errors="replace") as f:
                name = f.read().strip()
        except OSError:
            name = ""
        out.append((f"/dev/{os.path.basename(entry)}", name))
    return out


def list_devices(out: TextIO = sys.stdout) -> int:
    """Print serial ports (pyserial's list_ports), V4L2 cameras and the CAN interfaces python-can
    detects; exit code 0."""
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    print(f"serial ports ({len(ports)}):", file=out)
    for p in ports:
        print(f"  {p.device}  {p.description or ''}  {p.hwid or ''}".rstrip(), file=out)
    cameras = video_devices()
    print(f"cameras ({len(cameras)}; a bench camera source is the path, its index, or a stream URL):", file=out)
    for path, name in cameras:
        print(f"  {path}  {name}".rstrip(), file=out)
    try:
        import can

        configs = can.detect_available_configs()
    except Exception as exc:  # a broken CAN back end must not hide the serial ports
        print(f"CAN interfaces: detection failed: {exc}", file=out)
        return 0
    print(f"CAN interfaces ({len(configs)}):", file=out)
    for c in configs:
        print(f"  interface={c.get('interface')} channel={c.get('channel')}", file=out)
    return 0
