"""Seeded byte-level mutations of valid inputs: bit flips, truncation, insertion, deletion, duplication,
splicing and interesting bytes, plus random bytes. Format-specific mutations (length-field lies, CRCs
made right) live with each target."""

from __future__ import annotations

import random
from collections.abc import Sequence

INTERESTING = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF)
"""Bytes that sit on the edges of signed, unsigned and sentinel values."""


class Mutator:
    """One seeded stream of mutations; `mutate` picks one kind at random, the others do one each."""

    def __init__(self, seed: int | random.Random) -> None:
        self.rng = seed if isinstance(seed, random.Random) else random.Random(seed)

    def random(self, max_len: int = 64) -> bytes:
        """0..max_len random bytes."""
        return self.rng.randbytes(self.rng.randint(0, max_len))

    def flip(self, data: bytes, start: int = 0, bits: int | None = None) -> bytes:
        """1-3 distinct bits flipped at or after byte `start` (the whole input when it is shorter)."""
        if not data:
            return data
        start = start if start < len(data) else 0
        out = bytearray(data)
        span = 8 * (len(out) - start)
        for bit in self.rng.sample(range(span), min(span, bits or self.rng.randint(1, 3))):
            out[start + bit // 8] ^= 1 << (bit % 8)
        return bytes(out)

    def truncate(self, data: bytes) -> bytes:
        """A proper prefix."""
        return data[: self.rng.randrange(len(data))] if data else data

    def insert(self, data: bytes) -> bytes:
        """1-16 random or interesting bytes inserted anywhere."""
        at = self.rng.randint(0, len(data))
        n = self.rng.randint(1, 16)
        blob = bytes(self.rng.choice(INTERESTING) for _ in range(n)) if self.rng.random() < 0.3 \
            else self.rng.randbytes(n)
        return data[:at] + blob + data[at:]

    def delete(self, data: bytes) -> bytes:
        """A slice of 1-16 bytes removed."""
        if not data:
            return data
        at = self.rng.randrange(len(data))
        return data[:at] + data[at + self.rng.randint(1, 16):]

    def duplicate(self, data: bytes) -> bytes:
        """A slice repeated in place, or the whole input twice."""
        if not data or self.rng.random() < 0.3:
            return data + data
        a = self.rng.randrange(len(data))
        b = self.rng.randint(a + 1, min(len(data), a + 64))
        return data[:b] + data[a:b] + data[b:]

    def splice(self, data: bytes, other: bytes) -> bytes:
        """A prefix of `data` joined to a suffix of `other`."""
        return data[: self.rng.randint(0, len(data))] + other[self.rng.randint(0, len(other)):]

    def overwrite(self, data: bytes) -> bytes:
        """One to four bytes set to interesting values."""
        if not data:
            return data
        out = bytearray(data)
        for _ in range(self.rng.randint(1, 4)):
            out[self.rng.randrange(len(out))] = self.rng.choice(INTERESTING)
        return bytes(out)

    def mutate(self, data: bytes, others: Sequence[bytes] = ()) -> bytes:
        """One mutation of `data` chosen at random (a splice with one of `others` when given)."""
        kind = self.rng.randrange(7 if others else 6)
        if kind == 0:
            return self.flip(data)
        if kind == 1:
            return self.truncate(data)
        if kind == 2:
            return self.insert(data)
        if kind == 3:
            return self.delete(data)
        if kind == 4:
            return self.duplicate(data)
        if kind == 5:
            return self.overwrite(data)
        return self.splice(data, self.rng.choice(others))
