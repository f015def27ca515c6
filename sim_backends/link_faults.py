"""Seeded faults on an emulated serial link, shared by every emulated device that has one.

`*_rx` faults act on an intact frame or packet the device received (a dropped one is never seen;
a corrupted one has one bit flipped and goes through the device's parser again, so it usually
fails its CRC); `*_tx` faults on a reply the device sends. `delay_tx` holds a reply back by
`delay_s` (a device or adapter that answers late); the device sleeps `take_delay()` before sending.
Random faults draw from one seeded :class:`random.Random`, and only when their probability is
non-zero, so a seed gives the same fault sequence on every run; one-shot faults
(``plan.drop_next_rx(2)`` ...) are applied before any draw and give exact faults for tests. Every
injected fault is counted.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from typing import ClassVar


def flip_one_bit(data: bytes, rng: random.Random) -> bytes:
    """``data`` with one random bit of one random byte inverted."""
    out = bytearray(data)
    out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    return bytes(out)


@dataclass
class LinkFaults:
    """Probabilities and one-shot counts of lost and corrupted traffic, both ways, and their counters."""

    seed: int = 0
    corrupt_rx: float = 0.0
    corrupt_tx: float = 0.0
    drop_rx: float = 0.0
    drop_tx: float = 0.0
    delay_tx: float = 0.0
    delay_s: float = 0.0
    pending_drop_rx: int = field(default=0, init=False)
    pending_drop_tx: int = field(default=0, init=False)
    pending_corrupt_rx: int = field(default=0, init=False)
    pending_corrupt_tx: int = field(default=0, init=False)
    dropped_rx: int = field(default=0, init=False)
    dropped_tx: int = field(default=0, init=False)
    corrupted_rx: int = field(default=0, init=False)
    corrupted_tx: int = field(default=0, init=False)
    delayed_tx: int = field(default=0, init=False)
    delay_due_s: float = field(default=0.0, init=False)
    rng: random.Random = field(init=False, repr=False)

    #: the fields that are probabilities (a subclass adds its own)
    PROBABILITIES: ClassVar[tuple[str, ...]] = ("corrupt_rx", "corrupt_tx", "drop_rx", "drop_tx", "delay_tx")

    def __post_init__(self) -> None:
        for name in self.PROBABILITIES:
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{type(self).__name__}.{name} must be a probability in [0, 1], got {p}")
        if not 0.0 <= self.delay_s <= 10.0:
            raise ValueError(f"{type(self).__name__}.delay_s must be in [0, 10] s, got {self.delay_s}")
        self.rng = random.Random(self.seed)

    @staticmethod
    def _count(n: int) -> int:
        if n < 0:
            raise ValueError(f"a one-shot fault count must be >= 0, got {n}")
        return n

    def drop_next_rx(self, n: int = 1) -> None:
        """Lose the next ``n`` intact frames the device receives (it never sees them)."""
        self.pending_drop_rx += self._count(n)

    def drop_next_tx(self, n: int = 1) -> None:
        """Lose the next ``n`` replies (the requests are still executed)."""
        self.pending_drop_tx += self._count(n)

    def corrupt_next_rx(self, n: int = 1) -> None:
        """Flip one bit in each of the next ``n`` intact frames the device receives."""
        self.pending_corrupt_rx += self._count(n)

    def corrupt_next_tx(self, n: int = 1) -> None:
        """Flip one bit in each of the next ``n`` replies."""
        self.pending_corrupt_tx += self._count(n)

    def _chance(self, p: float) -> bool:
        return p > 0.0 and self.rng.random() < p

    # on_rx and on_tx draw like `_chance` with its test in line (`p > 0.0 and ...`): they run on every frame

    def on_rx(self, frame: bytes) -> bytes | None:
        """Receive faults for one intact frame: None if dropped, else (maybe) corrupted."""
        if self.pending_drop_rx > 0 or (self.drop_rx > 0.0 and self._chance(self.drop_rx)):
            self.pending_drop_rx = max(0, self.pending_drop_rx - 1)
            self.dropped_rx += 1
            return None
        if self.pending_corrupt_rx > 0 or (self.corrupt_rx > 0.0 and self._chance(self.corrupt_rx)):
            self.pending_corrupt_rx = max(0, self.pending_corrupt_rx - 1)
            self.corrupted_rx += 1
            return flip_one_bit(frame, self.rng)
        return frame

    def on_tx(self, frame: bytes) -> bytes | None:
        """Transmit faults for one reply: None if dropped, else (maybe) damaged (`_damage_tx`) or corrupted."""
        if self.pending_drop_tx > 0 or (self.drop_tx > 0.0 and self._chance(self.drop_tx)):
            self.pending_drop_tx = max(0, self.pending_drop_tx - 1)
            self.dropped_tx += 1
            return None
        if self.delay_s > 0.0 and self.delay_tx > 0.0 and self._chance(self.delay_tx):
            self.delayed_tx += 1
            self.delay_due_s += self.delay_s
        damaged = self._damage_tx(frame)
        if damaged is not None:
            return damaged
        if self.pending_corrupt_tx > 0 or (self.corrupt_tx > 0.0 and self._chance(self.corrupt_tx)):
            self.pending_corrupt_tx = max(0, self.pending_corrupt_tx - 1)
            self.corrupted_tx += 1
            return flip_one_bit(frame, self.rng)
        return frame

    def take_delay(self) -> float:
        """Seconds the device must wait before sending the replies drawn since the last call."""
        due, self.delay_due_s = self.delay_due_s, 0.0
        return due

    def _damage_tx(self, frame: bytes) -> bytes | None:
        """A device's own transmit fault, tried after drop and before corrupt (None: not this time)."""
        return None
