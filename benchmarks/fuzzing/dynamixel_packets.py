"""Fuzz target: the emulated Dynamixel bus's packet parser and dispatcher, fed host byte streams in memory.

Packets are built with struct + anycrc (`packet`, an encoder independent of the emulator's). Two
runs share the generators: `fuzz` feeds each input alone (in random pieces, then the line goes
idle) and hands every packet found to the `Dispatcher` and six emulated servos, counting an input
that yields no packet as rejected; `stream` is the burst test: inputs back to back in bursts, cut
at random, and every intact packet must come back in order (a parser that failed to resynchronise
after a rejection would lose thousands). Oracle of `fuzz`: every packet found is a substring of the
input with a good CRC (computed independently), an intact packet comes back whole, and a packet
with 1-3 bits flipped after its LEN never does (the CRC's polynomial catches every such error).
"""

from __future__ import annotations

import random
import struct
import time
from dataclasses import dataclass

import anycrc

from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from sim_backends.dynamixel.dispatch import Dispatcher
from sim_backends.dynamixel.packet import CrcFailure, Packet, PacketParser
from sim_backends.dynamixel.servo import Servo

CRC = anycrc.Model("CRC16-BUYPASS")
SERVO_IDS = (1, 2, 3, 4, 5, 6)


def packet(pid: int, inst: int, params: bytes = b"", *, stuffing: bool = False) -> bytes:
    """An independent encoder: header, ID, LEN, INST, params (optionally stuffed), CRC little-endian."""
    body = bytes((inst,)) + params
    if stuffing:
        body = body.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")
    frame = b"\xff\xff\xfd\x00" + struct.pack("<BH", pid, len(body) + 2) + body
    return frame + struct.pack("<H", CRC.calc(frame))


def random_valid(rng: random.Random, allow_fd_after_sync: bool) -> tuple[bytes, tuple[int, int, bytes]]:
    """A valid host packet (any ID, a likely instruction, any params) and its (id, instruction, params)."""
    pid = rng.choice((rng.randrange(0, 253), 0xFE))
    inst = rng.choice((0x01, 0x02, 0x03, 0x04, 0x05, 0x08, 0x82, 0x83, 0x8A, 0x92, 0x93, rng.randrange(256)))
    params = bytes(rng.randrange(256) for _ in range(rng.choice((0, 1, 4, 6, rng.randrange(40)))))
    if rng.random() < 0.1:
        params += b"\xff\xff\xfd" + bytes((rng.randrange(256),))
    stuffed = rng.random() < 0.5
    if not stuffed and not allow_fd_after_sync:
        params = params.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd\x00")  # an SDK packet cannot mean it
    return packet(pid, inst, params, stuffing=stuffed), (pid, inst, params)


def mutate(rng: random.Random, wire: bytes) -> bytes:
    """Bit flips, truncation, a length lie or a stray FD of stuffing (never the packet unchanged)."""
    out = bytearray(wire)
    kind = rng.randrange(4)
    if kind == 0:  # 1-3 distinct bit flips (the CRC's polynomial catches every such error)
        for bit in rng.sample(range(8 * len(out)), rng.randint(1, 3)):
            out[bit // 8] ^= 1 << (bit % 8)
    elif kind == 1:  # truncation
        del out[rng.randrange(4, len(out)):]
    elif kind == 2:  # length lie (never the true length)
        true_len = out[5] | out[6] << 8
        lie = rng.choice((0, 1, 2, true_len + rng.randint(1, 30), max(3, true_len - rng.randint(1, 3)), 0xFFFF))
        if lie == true_len:
            lie += 1
        out[5:7] = struct.pack("<H", lie)
    else:  # stuffing gone wrong: an FD inserted after the header
        out.insert(rng.randrange(7, len(out)), 0xFD)
    return bytes(out)


def _check(found: Packet | CrcFailure, data: bytes) -> None:
    raw = found.raw
    if isinstance(found, Packet) and (raw not in data or CRC.calc(raw[:-2]) != int.from_bytes(raw[-2:], "little")):
        raise GarbageAccepted(f"packet {raw.hex()} delivered with a bad CRC or not from the input")


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` inputs, each alone, through the parser and the dispatcher; see the module docstring."""
    rng = random.Random(seed)
    mutator = Mutator(rng)
    tally = Tally("dynamixel_emulator", watchdog)
    parser = PacketParser()
    dispatcher = Dispatcher()
    servos = [Servo(i) for i in SERVO_IDS]
    clock = [0.0]
    recent = [random_valid(rng, False)[0] for _ in range(8)]

    def feed(data: bytes) -> list[Packet | CrcFailure]:
        found: list[Packet | CrcFailure] = []
        i = 0
        while i < len(data):
            n = rng.randint(1, 200)
            found += parser.feed(data[i:i + n], clock[0])
            i += n
        clock[0] += 0.01
        return found + parser.poll(clock[0])

    for _ in range(count):
        wire, fields = random_valid(rng, allow_fd_after_sync=False)
        recent[rng.randrange(len(recent))] = wire
        roll = rng.random()
        if roll < 0.3:
            kind, data = "intact", wire
        elif roll < 0.45:
            kind, data = "flipped", mutator.flip(wire, start=7)
        elif roll < 0.65:
            kind, data = "mutated", mutate(rng, wire)
        elif roll < 0.9:
            kind, data = "mutated", mutator.mutate(wire, recent)
        else:
            kind, data = "random", mutator.random(48)

        def parse(kind: str = kind, data: bytes = data, wire: bytes = wire,
                  fields: tuple[int, int, bytes] = fields) -> bool:
            found = feed(data)
            packets = []
            for event in found:
                _check(event, data)
                hearing = [s for s in servos if s.protocol == 2]
                if isinstance(event, CrcFailure):
                    dispatcher.crc_failure(event, hearing)
                else:
                    packets.append(event)
                    dispatcher.handle(event, hearing, clock[0])
            if kind == "intact" and [(p.id, p.instruction, p.params) for p in packets] != [fields]:
                raise GarbageAccepted(f"an intact packet came back as {[p.raw.hex() for p in packets]}")
            if kind == "flipped" and any(p.raw == data[:len(wire)] for p in packets):
                raise GarbageAccepted("a packet with flipped bits passed its CRC")
            return bool(packets)

        tally.feed(parse, (), data)
    return tally


@dataclass(frozen=True)
class StreamResult:
    """What the burst stream gave back: intact packets sent and recovered, packets forged, the parser."""

    expected: int
    recovered: int
    packets: int
    parser: PacketParser
    seconds: float

    @property
    def lost(self) -> int:
        """Intact packets that did not come back."""
        return self.expected - self.recovered

    @property
    def forged(self) -> int:
        """Packets that came back but were never sent intact (a truncated packet completed by the next)."""
        return self.packets - self.recovered


def stream(count: int, seed: int = 20261214) -> StreamResult:
    """`count` random, intact and mutated packets back to back in bursts cut at random (see the docstring)."""
    rng = random.Random(seed)
    chunks: list[bytes] = []
    expected: list[tuple[int, int, bytes]] = []
    for _ in range(count):
        roll = rng.random()
        if roll < 0.45:
            wire, fields = random_valid(rng, allow_fd_after_sync=False)
            chunks.append(wire)
            expected.append(fields)
        elif roll < 0.85:
            chunks.append(mutate(rng, random_valid(rng, allow_fd_after_sync=True)[0]))
        else:
            chunks.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12))))
    rx = PacketParser()
    found: list[Packet | CrcFailure] = []
    start = time.perf_counter()
    t, k = 0.0, 0
    while k < len(chunks):  # bursts of packets, fed in random pieces, with idle gaps between bursts
        m = rng.randint(1, 200)
        burst = b"".join(chunks[k:k + m])
        k += m
        i = 0
        while i < len(burst):
            n = rng.randrange(1, 600)
            found += rx.feed(burst[i:i + n], t)
            i += n
        t += 0.01
        found += rx.poll(t)
    elapsed = time.perf_counter() - start
    packets = [(p.id, p.instruction, p.params) for p in found if isinstance(p, Packet)]
    # Every intact packet comes back, in order, except where the stream itself is ambiguous: a
    # truncated packet completed by the next bytes is a valid packet on the wire (and may take a
    # following packet's first byte with it).
    recovered, j = 0, 0
    for fields in packets:
        if j < len(expected) and fields == expected[j]:
            recovered, j = recovered + 1, j + 1
        elif fields in expected[j:j + 2]:
            j = expected.index(fields, j) + 1
            recovered += 1
    return StreamResult(len(expected), recovered, len(packets), rx, elapsed)
