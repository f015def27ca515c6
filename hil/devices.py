"""`hil devices`: the serial ports and CAN interfaces a physical bench could use."""

from __future__ import annotations

import sys
from typing import TextIO


def list_devices(out: TextIO = sys.stdout) -> int:
    """Print serial ports (pyserial's list_ports) and CAN interfaces python-can detects; exit code 0."""
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    print(f"serial ports ({len(ports)}):", file=out)
    for p in ports:
        print(f"  {p.device}  {p.description or ''}  {p.hwid or ''}".rstrip(), file=out)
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
