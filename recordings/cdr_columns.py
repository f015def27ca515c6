"""A channel's JointState or Float64MultiArray payloads (CDR) decoded into numpy blocks at once.

A channel's messages mostly share one layout: the same names or label, the same array lengths,
so the same bytes everywhere but the stamp and the float64 values. Rows are grouped by length,
the first row of a group is parsed, and every row whose layout bytes equal it gives its values
as a float64 view of the same byte columns: one numpy comparison and one copy per group instead
of a Python decode per message. Rows with another layout are peeled off and grouped the same way;
a row this parser cannot read (not little-endian CDR, a string that is not UTF-8, a short array)
is returned for the caller's generic decoder. The values are the bytes' float64s, so exactly
what mcap-ros2-support's decoder returns.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

_UINT32 = struct.Struct("<I")
_CDR_LE = (0, 1)  # encapsulation header bytes 0 and 1 of little-endian plain CDR
#: after this many layouts in one length group the rest is parsed row by row (the peeling is quadratic)
_MAX_LAYOUTS = 8


@dataclass(frozen=True)
class Block:
    """Rows of one layout: their indexes, the layout's key (names or label) and their values (rows x n)."""

    rows: np.ndarray
    key: Any
    values: np.ndarray


@dataclass(frozen=True)
class _Layout:
    key: Any
    values: tuple[int, int]  # start byte and count of the float64 array that is the result
    varying: tuple[tuple[int, int], ...]  # byte ranges that may differ between rows of the layout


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


def _joint_state_layout(data: bytes) -> _Layout:
    cursor = _Cursor(data)
    cursor.uint32()  # header.stamp.sec (int32, same width)
    cursor.uint32()  # header.stamp.nanosec
    cursor.string()  # header.frame_id
    names = tuple(cursor.string() for _ in range(cursor.uint32()))
    position, velocity, effort = cursor.float64s(), cursor.float64s(), cursor.float64s()
    return _Layout(names, position, ((4, 12), *((s, s + 8 * n) for s, n in (position, velocity, effort))))


def _float64_array_layout(data: bytes) -> _Layout:
    cursor = _Cursor(data)
    labels = []
    for _ in range(cursor.uint32()):
        labels.append(cursor.string())
        cursor.uint32()  # size
        cursor.uint32()  # stride
    cursor.uint32()  # data_offset
    values = cursor.float64s()
    return _Layout(labels[0] if labels else "", values, ((values[0], values[0] + 8 * values[1]),))


def _parse(layout_of: Callable[[bytes], _Layout], data: bytes) -> _Layout | None:
    if len(data) < 4 or (data[0], data[1]) != _CDR_LE:
        return None
    try:
        return layout_of(data)
    except (ValueError, struct.error, UnicodeDecodeError):
        return None


def _values(matrix: np.ndarray, start: int, count: int) -> np.ndarray:
    if count == 0:
        return np.empty((len(matrix), 0))
    return np.ascontiguousarray(matrix[:, start:start + 8 * count]).view("<f8")


def _blocks(data: list[bytes], layout_of: Callable[[bytes], _Layout]) -> tuple[list[Block], list[int]]:
    blocks: list[Block] = []
    unparsed: list[int] = []
    lengths = np.fromiter(map(len, data), np.int64, len(data))
    for length in np.unique(lengths).tolist():
        pending = np.flatnonzero(lengths == length)
        matrix = np.frombuffer(b"".join([data[i] for i in pending.tolist()]), np.uint8).reshape(len(pending), length)
        left = np.arange(len(pending))
        for _ in range(_MAX_LAYOUTS):
            if not left.size:
                break
            layout = _parse(layout_of, data[pending[left[0]]])
            if layout is None:
                unparsed.append(int(pending[left[0]]))
                left = left[1:]
                continue
            fixed = np.ones(length, bool)
            for begin, end in layout.varying:
                fixed[begin:end] = False
            rows = matrix[left]
            same = (rows[:, fixed] == rows[0, fixed]).all(axis=1)
            blocks.append(Block(pending[left[same]], layout.key, _values(rows[same], *layout.values)))
            left = left[~same]
        for i in left.tolist():  # many layouts of one length: row by row
            layout = _parse(layout_of, data[pending[i]])
            if layout is None:
                unparsed.append(int(pending[i]))
            else:
                blocks.append(Block(pending[i:i + 1], layout.key, _values(matrix[i:i + 1], *layout.values)))
    return blocks, unparsed


def joint_state_blocks(data: list[bytes]) -> tuple[list[Block], list[int]]:
    """JointState payloads as blocks keyed by their names tuple, values the positions; and the unparsed rows."""
    return _blocks(data, _joint_state_layout)


def float64_array_blocks(data: list[bytes]) -> tuple[list[Block], list[int]]:
    """Float64MultiArray payloads as blocks keyed by the first dimension's label (or ""), values the data;
    and the unparsed rows."""
    return _blocks(data, _float64_array_layout)


__all__ = ["Block", "float64_array_blocks", "joint_state_blocks"]
