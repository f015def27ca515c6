"""A channel's JointState or Float64MultiArray payloads (CDR) decoded into numpy blocks at once.

The layout parsers for `recordings.bulk.blocks`: a row's names (JointState) or first dimension's
label (Float64MultiArray), where its float64 values sit, and which bytes vary between rows of that
layout (the stamp, the values). A row this parser does not read (not little-endian plain CDR, a
string that is not UTF-8, an array past the end) is left to the caller's generic decoder.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

from recordings.bulk import Block, Layout, blocks

_UINT32 = struct.Struct("<I")
_CDR_LE = (0, 1)  # encapsulation header bytes 0 and 1 of little-endian plain CDR


class _Cursor:
    """Little-endian CDR reading; alignment counts from after the 4-byte encapsulation header."""

    def __init__(self, data: bytes) -> None:
        self.data, self.at = data, 4

    def _align(self, size: int) -> None:
        self.at += -(self.at - 4) % size

    def uint32(self) -> int:
        self._align(4)
        (value,) = _UINT32.unpack_from(self.data, self.at)
        self.at += 4
        return value

    def string(self) -> str:
        length = self.uint32()
        if length <= 1:
            self.at += length
            return ""
        text = self.data[self.at:self.at + length - 1].decode("utf-8")
        self.at += length
        return text

    def float64s(self) -> tuple[int, int]:
        count = self.uint32()
        if count:
            self._align(8)
        start = self.at
        self.at += 8 * count
        if self.at > len(self.data):
            raise ValueError("a float64 array runs past the end of the message")
        return start, count


def _doubles(start: int, count: int) -> np.ndarray:
    return start + 8 * np.arange(count)


def _joint_state_layout(data: bytes) -> Layout:
    cursor = _Cursor(data)
    cursor.uint32()  # header.stamp.sec (int32, same width)
    cursor.uint32()  # header.stamp.nanosec
    cursor.string()  # header.frame_id
    names = tuple(cursor.string() for _ in range(cursor.uint32()))
    position, velocity, effort = cursor.float64s(), cursor.float64s(), cursor.float64s()
    return Layout(names, _doubles(*position), ((4, 12), *((s, s + 8 * n) for s, n in (position, velocity, effort))))


def _float64_array_layout(data: bytes) -> Layout:
    cursor = _Cursor(data)
    labels = []
    for _ in range(cursor.uint32()):
        labels.append(cursor.string())
        cursor.uint32()  # size
        cursor.uint32()  # stride
    cursor.uint32()  # data_offset
    start, count = cursor.float64s()
    return Layout(labels[0] if labels else "", _doubles(start, count), ((start, start + 8 * count),))


def _parser(layout_of: Callable[[bytes], Layout]) -> Callable[[bytes], Layout | None]:
    def parse(data: bytes) -> Layout | None:
        if len(data) < 4 or (data[0], data[1]) != _CDR_LE:
            return None
        try:
            return layout_of(data)
        except (ValueError, struct.error, UnicodeDecodeError):
            return None

    return parse


_JOINT_STATE, _FLOAT64_ARRAY = _parser(_joint_state_layout), _parser(_float64_array_layout)


def joint_state_blocks(data: list[bytes]) -> tuple[list[Block], list[int]]:
    """JointState payloads as blocks keyed by their names tuple, values the positions; and the unparsed rows."""
    return blocks(data, _JOINT_STATE)


def float64_array_blocks(data: list[bytes]) -> tuple[list[Block], list[int]]:
    """Float64MultiArray payloads as blocks keyed by the first dimension's label (or ""), values the data;
    and the unparsed rows."""
    return blocks(data, _FLOAT64_ARRAY)


__all__ = ["Block", "float64_array_blocks", "joint_state_blocks"]
