"""Random CAN frames for fuzzing: mostly aimed at the profile's COB-IDs of the nodes on the bus.

A frame picks a COB-ID kind (NMT, SYNC/EMCY, TPDO1/2, RPDO1, SDO either way, heartbeat, or any
11-bit ID), a node (one on the bus, or not), a DLC (the profile's length half of the time),
random data (a heartbeat's state mostly a real NMT state), and now and then a 29-bit ID, the
remote flag, CAN FD or the error flag (with random error-class bits; bus-off only if asked).
"""

from __future__ import annotations

import random
from collections.abc import Sequence

import can

BUS_OFF = 0x40
"""The error class bit of a controller gone bus-off (SocketCAN's CAN_ERR_BUSOFF)."""
KINDS = {"nmt": (0x000, 2), "emcy": (0x080, 8), "tpdo1": (0x180, 6), "rpdo1": (0x200, 6), "tpdo2": (0x280, 8),
         "sdo_tx": (0x580, 8), "sdo_rx": (0x600, 8), "heartbeat": (0x700, 1)}
"""COB-ID base and the profile's data length of each kind (NMT and SYNC do not add a node ID)."""
NMT_STATES = (0x00, 0x04, 0x05, 0x7F)


def frame(rng: random.Random, nodes: Sequence[int], bus_off: bool = False) -> can.Message:
    """One random frame (see the module docstring)."""
    kind = rng.choice((*KINDS, "sync", "any"))
    node = rng.choice(nodes) if rng.random() < 0.85 else rng.randint(0, 127)
    if kind == "any":
        cob, length = rng.randrange(0x800), 8
    elif kind == "sync":
        cob, length = 0x080, 0
    else:
        base, length = KINDS[kind]
        cob = base if kind == "nmt" else base + node
    dlc = length if rng.random() < 0.5 else rng.randint(0, 8)
    data = bytearray(rng.randbytes(dlc))
    if kind == "heartbeat" and dlc and rng.random() < 0.8:
        data[0] = rng.choice(NMT_STATES) | (0x80 if rng.random() < 0.3 else 0)
    roll = rng.random()
    if roll < 0.04:
        error_class = rng.randrange(0x20000000) & ~(0 if bus_off else BUS_OFF)
        return can.Message(arbitration_id=error_class, is_error_frame=True, dlc=8, data=bytes(8))
    if roll < 0.08:
        return can.Message(arbitration_id=cob, is_remote_frame=True, dlc=dlc, is_extended_id=False)
    if roll < 0.15:
        return can.Message(arbitration_id=cob | (rng.randrange(0x40000) << 11 if rng.random() < 0.5 else 0),
                           data=data, is_extended_id=True)
    if roll < 0.18:
        return can.Message(arbitration_id=cob, data=bytes(data) + rng.randbytes(rng.choice((4, 8, 56))),
                           is_extended_id=False, is_fd=True)
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)
