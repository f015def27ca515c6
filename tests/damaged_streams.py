"""Byte streams for the wire parsers' property tests: frames with noise between them, bits flipped, cut anywhere."""

from __future__ import annotations

from collections.abc import Iterator, Sequence


def damaged_stream(parts: Sequence[tuple[bytes, bytes]], damage: Sequence[tuple[int, int]]) -> bytes:
    """The (noise, frame) parts joined, with each (position, mask) of `damage` XORed into the byte there."""
    stream = bytearray(b"".join(noise + frame for noise, frame in parts))
    for at, flip in damage:
        stream[at % len(stream)] ^= flip
    return bytes(stream)


def chunks(data: bytes, cuts: Sequence[int]) -> Iterator[bytes]:
    """`data` cut at each of `cuts` (taken modulo its length + 1, in order), the rest last; empty chunks included."""
    start = 0
    for cut in [*sorted(c % (len(data) + 1) for c in cuts), len(data)]:
        yield data[start:cut]
        start = max(start, cut)
