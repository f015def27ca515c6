"""Fuzz target: the emulated pulse card's receiver and command handler, fed byte streams in memory.

Each input (a valid request frame, a mutated one, a frame-level lie, or random bytes) is fed to
the card's `Receiver` in random pieces (a damaged one sometimes with gaps longer than the 5 ms
inter-byte timeout), then the line goes idle; every frame found goes to the `PulseCard` (one card for the whole run, so
its state wanders: configured, enabled, faulted), and every reply is encoded. The receiver never
raises, so "rejected" is an input that yields no frame. Oracle: every frame found is a substring
of the input whose CRC checks (computed independently); an intact request always comes back whole;
a request with bits flipped after its LEN never does (CRC-16 catches every 1-3 bit error).
"""

from __future__ import annotations

import random

import anycrc

from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.pulse_card_frames import N_AXES, lie, request
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from drivers.pulse_card.wire import encode_frame
from sim_backends.pulse_card.card import PulseCard
from sim_backends.pulse_card.receiver import Frame, Receiver
from sim_backends.pulse_card.receiver import encode_frame as card_encode

_CRC = anycrc.Model("CRC16-IBM-3740")


def _check(frame: Frame, data: bytes) -> None:
    raw = frame.raw
    if raw not in data:
        raise GarbageAccepted(f"frame {raw.hex()} is not in the input")
    if _CRC.calc(raw[1:-2]) != int.from_bytes(raw[-2:], "big") or raw[1] != len(frame.payload) + 2:
        raise GarbageAccepted(f"frame {raw.hex()} delivered with a bad CRC or LEN")


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` inputs through the receiver and the card; see the module docstring."""
    rng = random.Random(seed)
    mutator = Mutator(rng)
    tally = Tally("pulse_card_emulator", watchdog)
    card = PulseCard(N_AXES, mode="lockstep")
    receiver = Receiver()
    clock = [0.0]
    recent: list[bytes] = [encode_frame(*request(rng)) for _ in range(8)]

    def feed(data: bytes, gaps: bool) -> list[Frame]:
        found: list[Frame] = []
        i = 0
        while i < len(data):
            n = rng.randint(1, 64)
            if gaps and rng.random() < 0.05:
                clock[0] += 0.006  # longer than the inter-byte timeout
            found += receiver.feed(data[i:i + n], clock[0])
            i += n
        clock[0] += 0.01
        found += receiver.poll(clock[0])
        return found

    for _ in range(count):
        roll = rng.random()
        seq, cmd, payload = request(rng)
        frame = encode_frame(seq, cmd, payload)
        recent[rng.randrange(len(recent))] = frame
        if roll < 0.3:
            kind, data = "intact", frame
        elif roll < 0.45:
            kind, data = "flipped", mutator.flip(frame, start=2)
        elif roll < 0.75:
            kind, data = "mutated", mutator.mutate(frame, recent)
        elif roll < 0.9:
            kind, data = "lie", lie(rng, frame)
        else:
            kind, data = "random", mutator.random(96)

        def parse(kind: str = kind, data: bytes = data, expected: bytes = frame) -> bool:
            found = feed(data, gaps=kind != "intact")
            for got in found:
                _check(got, data)
                reply = card.handle(got.seq, got.cmd, got.payload, clock[0])
                card_encode(reply.seq, reply.code, reply.payload)
            if kind == "intact" and [f.raw for f in found] != [expected]:
                raise GarbageAccepted(f"an intact frame came back as {[f.raw.hex() for f in found]}")
            if kind == "flipped" and any(f.raw == data[:len(expected)] for f in found):
                raise GarbageAccepted("a frame with flipped bits passed its CRC")
            return bool(found)

        tally.feed(parse, (), data)
    return tally
