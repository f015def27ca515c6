"""Fuzz target: the emulated CiA 402 drives' receiver (sim_backends/can_drive: the bus's routing, NMT, SYNC,
RPDO, the SDO server, heartbeats) fed one frame at a time in memory.

Six drives on a started `CanDriveBus` (a virtual channel, with a second bus object on it that hears
what they send); each input is handed to the bus's frame handler (`CanDriveBus._dispatch`) in this
thread, under its lock, as its own thread does (which would count an exception as an internal error
and log it; here it is a crash). Inputs: random frames (can_frames.py), plausible ones (NMT
commands, SYNC, RPDO1 with real controlwords, expedited SDO reads and writes of the drive's own
objects) and those with bits flipped or their DLC changed. "Rejected" is a frame a counter says was
ignored (not ours, a wrong length, a state that forbids it, an SDO abort). Oracle: a frame that is
not ours (remote, error, 29-bit, FD, no drive's COB-ID) changes no drive; every frame a drive sends
is a classic frame of at most 8 bytes, its TPDOs as long as their mapping, and the 402 state stays
one of the profile's.
"""

from __future__ import annotations

import random
import struct
from typing import Any

import can

from benchmarks.fuzzing.can_frames import frame
from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from sim_backends.can_drive import state402 as s402
from sim_backends.can_drive.bus import CanDriveBus
from sim_backends.can_drive.drive import DriveSpec, EmulatedDrive
from sim_backends.can_drive.objects import variables

NODES = (1, 2, 3, 4, 5, 6)
CONTROLWORDS = (0x00, 0x02, 0x06, 0x07, 0x0F, 0x1F, 0x80, 0x0B)
STATES = frozenset(s402.STATES)


def _plausible(rng: random.Random, drive: EmulatedDrive) -> can.Message:
    roll = rng.random()
    node = drive.node_id
    if roll < 0.1:
        data = bytes((rng.choice((0x01, 0x02, 0x80, 0x81, 0x82, rng.randrange(256))), rng.choice((0, node))))
        return can.Message(arbitration_id=0x000, data=data, is_extended_id=False)
    if roll < 0.3:
        return can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
    if roll < 0.55:
        data = struct.pack("<Hi", rng.choice(CONTROLWORDS), rng.randint(-2**31, 2**31 - 1))
        return can.Message(arbitration_id=0x200 + node, data=data, is_extended_id=False)
    var = rng.choice(variables(drive.od))
    if rng.random() < 0.4:  # expedited upload request
        data = struct.pack("<BHB4x", 0x40, var.index, var.subindex)
    else:  # expedited download of 1-4 bytes (the object's size, or not)
        size = rng.choice((len(var) // 8 if 8 <= len(var) <= 32 else 4, rng.randint(1, 4)))
        command = 0x23 | ((4 - size) << 2)
        data = struct.pack("<BHB", command, var.index, var.subindex) + rng.randbytes(size) + bytes(4 - size)
    return can.Message(arbitration_id=0x600 + node, data=data, is_extended_id=False)


def _damaged(rng: random.Random, mutator: Mutator, msg: can.Message) -> can.Message:
    data = bytes(msg.data)
    data = mutator.flip(data) if data and rng.random() < 0.5 else mutator.mutate(data)
    return can.Message(arbitration_id=msg.arbitration_id, data=data[:8], is_extended_id=False)


def _ignored(bus: CanDriveBus) -> int:
    c = bus.counters
    total = c.unknown_frames + c.bad_broadcasts + c.silent_ignored
    for d in bus.drives:
        total += d.counters.bad_frames + d.counters.ignored_in_state + d.counters.sdo_aborts
    return total


def _fingerprint(bus: CanDriveBus) -> list[Any]:
    return [(*vars(d.counters).values(), d.state, d.nmt_state) for d in bus.drives]


def _ours(msg: can.Message, bus: CanDriveBus) -> bool:
    if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
        return False
    cob = msg.arbitration_id
    return cob in (0x000, 0x080) or any(cob in (0x600 + d.node_id, d.rpdo_cob(), 0x700 + d.consumer()[0],
                                                d.sync_cob()) for d in bus.drives)


def _check_sent(sniffer: can.BusABC, bus: CanDriveBus) -> None:
    while (msg := sniffer.recv(timeout=0)) is not None:
        if msg.is_extended_id or msg.is_fd or msg.is_remote_frame or len(msg.data) > 8:
            raise GarbageAccepted(f"a drive sent {msg}")
        for d in bus.drives:
            for k, (com, mapping) in enumerate(((0x1800, 0x1A00), (0x1801, 0x1A01))):
                cob = d.values[com, 1] & 0x7FF
                if msg.arbitration_id == cob and msg.arbitration_id == 0x180 + 0x100 * k + d.node_id and \
                        len(msg.data) != d._pdo_length(mapping):
                    raise GarbageAccepted(f"node {d.node_id} sent a TPDO{k + 1} of {len(msg.data)} bytes: {msg}")


class Drives:
    """Six emulated drives on a started bus, each frame handed to the bus's frame handler (a context manager).

    `handle(msg)` checks what the drives did (GarbageAccepted); True unless a counter says the frame was
    ignored.
    """

    def __init__(self) -> None:
        self.bus = CanDriveBus([DriveSpec(n, f"joint{n}", gripper_drive=n == 6) for n in NODES], mode="lockstep")
        self.bus.start()
        self.sniffer = can.Bus(interface="virtual", channel=self.bus.channel, receive_own_messages=False)

    def __enter__(self) -> Drives:
        return self

    def __exit__(self, *exc: object) -> None:
        self.sniffer.shutdown()
        self.bus.stop()

    def handle(self, msg: can.Message) -> bool:
        """One frame in; see the class docstring."""
        bus = self.bus
        with bus.lock:
            ours = _ours(msg, bus)
            before, ignored = _fingerprint(bus), _ignored(bus)
            bus._dispatch(msg)
            if not ours and _fingerprint(bus) != before:
                raise GarbageAccepted(f"a frame that is not the drives' changed them: {msg}")
            for d in bus.drives:
                if d.state not in STATES:
                    raise GarbageAccepted(f"node {d.node_id} in state {d.state!r}")
            rejected = _ignored(bus) > ignored
        _check_sent(self.sniffer, bus)
        return not rejected


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` frames into six emulated drives; see the module docstring."""
    rng = random.Random(seed)
    mutator = Mutator(rng)
    tally = Tally("can_drives", watchdog)
    with Drives() as drives:
        for _ in range(count):
            roll = rng.random()
            drive = rng.choice(drives.bus.drives)
            if roll < 0.45:
                msg = frame(rng, NODES)
            elif roll < 0.8:
                msg = _plausible(rng, drive)
            else:
                msg = _damaged(rng, mutator, _plausible(rng, drive))
            tally.feed(lambda msg=msg: drives.handle(msg), (), msg)
    return tally
