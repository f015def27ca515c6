"""Status packets for fuzzing the Dynamixel driver's reply path: encoders, a seeded mutator, loop:// ports.

Status packets are built with the SDK's own CRC (`Protocol2PacketHandler.updateCRC`), stuffed as
a servo sends them; `fast` builds a Fast Sync Read reply (one packet, a CRC after every slot).
`ReplyMutator` damages them in the ways a bus does and in the ways a lying device would (a LEN,
ID, instruction or error byte changed with the CRC made right, so that it gets past the CRC).
`LoopPort` is pyserial's loop:// port with a bytearray queue; `Responder` answers every
instruction with a mutated reply instead of an echo. A `Batch` says which data blocks only a
packet with a bad CRC carried, so a target can tell garbage taken as valid.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from typing import Any

from dynamixel_sdk import Protocol2PacketHandler
from serial.urlhandler import protocol_loop

from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.driver import STATE_LENGTH

IDS = (1, 2, 3, 4, 5, 6)
_PH = Protocol2PacketHandler()
_SYNC = b"\xff\xff\xfd"


def crc(frame: bytes | bytearray) -> bytes:
    """The SDK's CRC of `frame`, little-endian."""
    value = _PH.updateCRC(0, list(frame), len(frame))
    return bytes((value & 0xFF, value >> 8))


def status(dxl_id: int, error: int, params: bytes) -> bytes:
    """A status packet (INST 0x55, ERR, params), stuffed as a servo sends it."""
    body = bytes((0x55, error)) + params
    body = body.replace(_SYNC, _SYNC + b"\xfd")
    frame = b"\xff\xff\xfd\x00" + bytes((dxl_id,)) + (len(body) + 2).to_bytes(2, "little") + body
    return frame + crc(frame)


def fast(errors: list[int], datas: list[bytes]) -> bytes:
    """A Fast Sync Read reply of IDS: ERR, ID, DATA and a CRC (over everything before it) per servo."""
    length = 1 + sum(len(d) + 4 for d in datas)
    frame = bytearray(b"\xff\xff\xfd\x00\xfe" + length.to_bytes(2, "little") + b"\x55")
    for dxl_id, error, data in zip(IDS, errors, datas, strict=True):
        frame += bytes((error, dxl_id)) + data
        frame += crc(frame)
    return bytes(frame)


class ReplyMutator:
    """Seeded mutations of a valid packet, some with the CRC recomputed so they get past it.

    `last_bad_crc` is True when the last `mutate` left a packet whose CRC no longer matches.
    """

    def __init__(self, seed: int | random.Random) -> None:
        self.rng = seed if isinstance(seed, random.Random) else random.Random(seed)
        self.last_bad_crc = False

    def data(self, n: int) -> bytes:
        """`n` random bytes, sometimes only stuffing-prone ones (FF, FD, 00)."""
        r = self.rng
        if r.random() < 0.1:
            return bytes(r.choice((0xFF, 0xFD, 0x00)) for _ in range(n))
        return r.randbytes(n)

    def error(self) -> int:
        """A status error byte: mostly 0, sometimes the Alert bit, sometimes anything."""
        r = self.rng.random()
        return 0 if r < 0.8 else 0x80 if r < 0.9 else self.rng.randrange(256)

    def _recrc(self, frame: bytearray) -> bytes:
        return bytes(frame[:-2]) + crc(frame[:-2]) if len(frame) >= 9 else bytes(frame)

    def mutate(self, packet: bytes) -> bytes:
        """One mutation of `packet` (or, one time in twelve, the packet unchanged)."""
        r = self.rng
        p = bytearray(packet)
        kind = r.randrange(12)
        self.last_bad_crc = kind == 1
        if kind == 0:
            return packet
        if kind == 1:  # bit flips, CRC left wrong
            for _ in range(r.randint(1, 3)):
                i = r.randrange(len(p))
                p[i] ^= 1 << r.randrange(8)
            return bytes(p)
        if kind == 2:  # bit flips after the header, CRC made right
            for _ in range(r.randint(1, 3)):
                i = r.randrange(4, len(p) - 2)
                p[i] ^= 1 << r.randrange(8)
            return self._recrc(p)
        if kind == 3:  # truncated
            return bytes(p[: r.randrange(len(p))])
        if kind == 4:  # garbage
            return self.data(r.randrange(0, 48))
        if kind == 5:  # any LEN, CRC over what is there
            p[5:7] = r.randrange(0x10000).to_bytes(2, "little")
            return self._recrc(p)
        if kind == 6:  # a tiny LEN (0..5) with a CRC that matches that LEN: the SDK's short-packet path
            n = r.randrange(6)
            p[5:7] = n.to_bytes(2, "little")
            head = bytes(p[: 5 + max(n, 0)])
            return head + crc(head) + self.data(r.randrange(8))
        if kind == 7:  # another ID or instruction
            if r.random() < 0.5:
                p[4] = r.randrange(256)
            else:
                p[7] = r.randrange(256)
            return self._recrc(p)
        if kind == 8:  # any error byte
            p[8] = r.randrange(256)
            return self._recrc(p)
        if kind == 9:  # a header or stuffing inside the body
            i = r.randrange(7, len(p) - 2)
            p[i:i] = r.choice((b"\xff\xff\xfd", b"\xff\xff\xfd\xfd", b"\xff\xff\xfd\x00"))
            p[5:7] = (len(p) - 7).to_bytes(2, "little")
            return self._recrc(p)
        if kind == 10:  # garbage before, or twice
            return self.data(r.randrange(1, 12)) + (packet if r.random() < 0.5 else packet + packet)
        return bytes(p[: r.randrange(4, len(p))]) + packet  # a cut packet, then a whole one


@dataclass(frozen=True)
class Batch:
    """The replies of one (Fast) Sync Read: their bytes, how many packets, whether any was mutated,
    and `forbidden`: per ID, the data block that only a packet with a bad CRC carried (garbage a
    receiver must not take)."""

    wire: bytes
    packets: int
    intact: bool
    forbidden: dict[int, bytes] = field(default_factory=dict)


def batch(m: ReplyMutator, fast_read: bool, mutate: float) -> Batch:
    """The replies of one (Fast) Sync Read of the state block from IDS, each mutated with probability `mutate`."""
    datas = [m.data(STATE_LENGTH) for _ in IDS]
    errors = [m.error() for _ in IDS]
    forbidden: dict[int, bytes] = {}
    if fast_read:
        packet = fast(errors, datas)
        if m.rng.random() >= mutate:
            return Batch(packet, 1, True)
        wire = m.mutate(packet)
        if m.last_bad_crc and len(wire) == len(packet) and _SYNC not in packet[4:]:
            slot = STATE_LENGTH + 4
            for k, dxl_id in enumerate(IDS):
                block = wire[10 + k * slot:10 + k * slot + STATE_LENGTH]
                if block != datas[k]:
                    forbidden[dxl_id] = block
        return Batch(wire, 1, wire == packet, forbidden)
    out = b""
    intact = True
    for dxl_id, error, data in zip(IDS, errors, datas, strict=True):
        packet = status(dxl_id, error, data)
        if m.rng.random() < mutate:
            wire = m.mutate(packet)
            if m.last_bad_crc and len(wire) == len(packet) and _SYNC not in packet[4:] and wire[9:-2] != data:
                forbidden[dxl_id] = wire[9:-2]
            intact = intact and wire == packet
            packet = wire
        out += packet
    return Batch(out, len(IDS), intact, forbidden)


class LoopPort(protocol_loop.Serial):
    """pyserial's loop:// port with a bytearray for its queue (the stock one queues byte by byte,
    three quarters of the run time at 100k packets)."""

    def __init__(self) -> None:
        self.buf = bytearray()
        super().__init__("loop://", timeout=0)

    def write(self, data: Any) -> int:
        """Queue `data` to be read back."""
        self.buf += bytes(data)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        """Up to `size` queued bytes, at once."""
        out = bytes(self.buf[:size])
        del self.buf[:size]
        return out

    @property
    def in_waiting(self) -> int:
        """Bytes queued."""
        return len(self.buf)

    def reset_input_buffer(self) -> None:
        """Drop what is queued."""
        self.buf.clear()


def loop_bus() -> DynamixelBus:
    """A DynamixelBus on a LoopPort with reply deadlines of a fraction of a millisecond."""
    bus = DynamixelBus("loop://", 1_000_000, latency_timer_ms=0.0)
    bus.open()  # the URL PortHandler opens loop://; its queue is then swapped for a faster one
    stock = bus.port.attach(LoopPort())
    assert stock is not None
    stock.close()
    bus.port.margin_ms = 0.05
    bus.port.tx_time_per_byte = 1e-4
    return bus


class Responder(LoopPort):
    """A loop:// port that answers every instruction packet with a (mutated) reply instead of an echo."""

    def __init__(self, mutator: ReplyMutator) -> None:
        super().__init__()
        self.m = mutator
        self.packets = 0

    def write(self, data: Any) -> int:
        """Answer the instruction in `data` (Sync Read, Fast Sync Read, READ, PING, WRITE, REBOOT)."""
        raw = bytes(data)
        if len(raw) < 8:
            return len(raw)
        dxl_id, inst = raw[4], raw[7]
        reply = b""
        if inst in (0x82, 0x8A):  # Sync Read / Fast Sync Read of the state block
            replies = batch(self.m, inst == 0x8A, mutate=0.6)
            reply = replies.wire
            self.packets += replies.packets
        elif inst == 0x02:  # READ: a status with `length` bytes
            length = raw[10] | raw[11] << 8
            reply = self.m.mutate(status(dxl_id, self.m.error(), self.m.data(length)))
            self.packets += 1
        elif inst in (0x01, 0x03, 0x08):  # PING, WRITE, REBOOT
            params = bytes((0xFC, 0x03, 52)) if inst == 0x01 else b""
            reply = self.m.mutate(status(dxl_id, self.m.error(), params))
            self.packets += 1
        self.buf += reply
        return len(raw)
