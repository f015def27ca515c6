"""Wire faults for the emulated card: lost and corrupted frames, and a card gone silent.

Random faults draw from one seeded :class:`random.Random`, and only when their probability
is non-zero, so a seed gives the same fault sequence on every run. One-shot faults
(``plan.drop_next_rx(2)`` ...) give exact faults for tests. Every injected fault is counted.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field


def _flip_one_bit(frame: bytes, rng: random.Random) -> bytes:
    """``frame`` with one random bit of one random byte inverted."""
    out = bytearray(frame)
    out[rng.randrange(len(out))] ^= 1 << rng.randrange(8)
    return bytes(out)


@dataclass
class FaultPlan:
    """What goes wrong on the wire, per frame.

    ``*_rx`` faults act on a good frame the card has received (a corrupted one then fails
    its CRC and is counted as a CRC error by the card; a dropped one is never seen),
    ``*_tx`` faults on a reply the card sends. The one-shot methods (:meth:`drop_next_rx`
    ...) arm faults for the next N frames, applied before any random draw. ``silent``: the card stays plugged but
    ignores every byte (no execution, no reply); its watchdog keeps running.
    """

    seed: int = 0
    corrupt_rx: float = 0.0
    corrupt_tx: float = 0.0
    drop_rx: float = 0.0
    drop_tx: float = 0.0
    silent: bool = False
    pending_drop_rx: int = field(default=0, init=False)
    pending_drop_tx: int = field(default=0, init=False)
    pending_corrupt_rx: int = field(default=0, init=False)
    pending_corrupt_tx: int = field(default=0, init=False)
    dropped_rx: int = field(default=0, init=False)
    dropped_tx: int = field(default=0, init=False)
    corrupted_rx: int = field(default=0, init=False)
    corrupted_tx: int = field(default=0, init=False)
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("corrupt_rx", "corrupt_tx", "drop_rx", "drop_tx"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"FaultPlan.{name} must be a probability in [0, 1], got {p}")
        self.rng = random.Random(self.seed)

    @staticmethod
    def _count(n: int) -> int:
        if n < 0:
            raise ValueError(f"a one-shot fault count must be >= 0, got {n}")
        return n

    def drop_next_rx(self, n: int = 1) -> None:
        """Lose the next ``n`` good frames the card receives (it never sees them)."""
        self.pending_drop_rx += self._count(n)

    def drop_next_tx(self, n: int = 1) -> None:
        """Lose the next ``n`` replies (the requests are still executed)."""
        self.pending_drop_tx += self._count(n)

    def corrupt_next_rx(self, n: int = 1) -> None:
        """Flip one bit in each of the next ``n`` good frames the card receives."""
        self.pending_corrupt_rx += self._count(n)

    def corrupt_next_tx(self, n: int = 1) -> None:
        """Flip one bit in each of the next ``n`` replies."""
        self.pending_corrupt_tx += self._count(n)

    def _chance(self, p: float) -> bool:
        return p > 0.0 and self.rng.random() < p

    def on_rx(self, frame: bytes) -> bytes | None:
        """Apply receive faults to one good frame: None if dropped, else (maybe) corrupted."""
        if self.pending_drop_rx > 0 or self._chance(self.drop_rx):
            self.pending_drop_rx = max(0, self.pending_drop_rx - 1)
            self.dropped_rx += 1
            return None
        if self.pending_corrupt_rx > 0 or self._chance(self.corrupt_rx):
            self.pending_corrupt_rx = max(0, self.pending_corrupt_rx - 1)
            self.corrupted_rx += 1
            return _flip_one_bit(frame, self.rng)
        return frame

    def on_tx(self, frame: bytes) -> bytes | None:
        """Apply transmit faults to one reply: None if dropped, else (maybe) corrupted."""
        if self.pending_drop_tx > 0 or self._chance(self.drop_tx):
            self.pending_drop_tx = max(0, self.pending_drop_tx - 1)
            self.dropped_tx += 1
            return None
        if self.pending_corrupt_tx > 0 or self._chance(self.corrupt_tx):
            self.pending_corrupt_tx = max(0, self.pending_corrupt_tx - 1)
            self.corrupted_tx += 1
            return _flip_one_bit(frame, self.rng)
        return frame
