"""Decoding many messages of one channel at once, by their shared byte layout.

A channel's messages mostly share one layout: the same names or frames, the same array lengths,
so the same bytes everywhere but a few varying ranges (stamps, float64 values). `blocks` groups
the rows by length, parses the first row of a group with the given layout parser, and takes
every row whose non-varying bytes equal it as the same layout: its float64 values are read at the
layout's byte offsets for all those rows in one numpy gather. Rows with another layout are peeled
off and grouped the same way; a row the parser cannot read is left to the caller's generic
decoder. The values are the bytes' own float64s, so exactly what a per-message decoder returns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

#: after this many layouts in one length group the rest is parsed row by row (the peeling is quadratic)
_MAX_LAYOUTS = 8


@dataclass(frozen=True)
class Layout:
    """One row's layout: its key (names, label, frames), the byte offsets of its float64 values (-1: absent,
    read as 0.0), and the byte ranges that may differ between rows of this layout."""

    key: Any
    offsets: np.ndarray
    varying: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class Block:
    """Rows of one layout: their indexes, the layout's key and their values (rows x offsets)."""

    rows: np.ndarray
    key: Any
    values: np.ndarray


def _values(matrix: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    if not len(offsets):
        return np.empty((len(matrix), 0))
    present = offsets >= 0
    at = np.where(present, offsets, 0)[:, None] + np.arange(8)
    values = np.ascontiguousarray(matrix[:, at]).view("<f8")[..., 0]
    return np.where(present, values, 0.0) if not present.all() else values


def blocks(data: list[bytes], layout_of: Callable[[bytes], Layout | None]) -> tuple[list[Block], list[int]]:
    """The rows of `data` in blocks of one layout each, and the rows `layout_of` could not parse (None)."""
    out: list[Block] = []
    unparsed: list[int] = []
    lengths = np.fromiter(map(len, data), np.int64, len(data))
    for length in np.unique(lengths).tolist():
        pending = np.flatnonzero(lengths == length)
        one_length = len(pending) == len(data)  # the common case: no gathering of rows
        matrix = np.frombuffer(b"".join(data if one_length else [data[i] for i in pending.tolist()]),
                               np.uint8).reshape(len(pending), length)
        left = np.arange(len(pending))
        for _ in range(_MAX_LAYOUTS):
            if not left.size:
                break
            layout = layout_of(data[pending[left[0]]])
            if layout is None:
                unparsed.append(int(pending[left[0]]))
                left = left[1:]
                continue
            fixed = np.ones(length, bool)
            for begin, end in layout.varying:
                fixed[begin:end] = False
            rows = matrix if len(left) == len(matrix) else matrix[left]
            same = ~((rows != rows[0]) & fixed).any(axis=1)
            if same.all():
                out.append(Block(pending[left], layout.key, _values(rows, layout.offsets)))
                left = left[:0]
                break
            out.append(Block(pending[left[same]], layout.key, _values(rows[same], layout.offsets)))
            left = left[~same]
        for i in left.tolist():  # many layouts of one length: row by row
            layout = layout_of(data[pending[i]])
            if layout is None:
                unparsed.append(int(pending[i]))
            else:
                out.append(Block(pending[i:i + 1], layout.key, _values(matrix[i:i + 1], layout.offsets)))
    return out, unparsed


__all__ = ["Block", "Layout", "blocks"]
