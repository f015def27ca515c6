"""/tf as per-frame columns: each child frame's parent, rows, translations and rotations.

`frames_from_payloads` reads foxglove.FrameTransforms protobuf payloads in bulk
(`recordings.bulk.blocks`): the layout parser walks one row's wire format (the frames' names, where
each translation and rotation double sits, the stamps as varying bytes) and every row of that
layout gives its doubles in one gather. A double that is absent (proto3 leaves out zeros) reads as
0.0, as the protobuf decoder has it. A row with anything else in it (another field, a repeated
field, a name that is not UTF-8) is decoded by the caller's protobuf decoder instead;
`frames_from_messages` takes decoded messages. Both give the same `FrameColumns`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from recordings.bulk import Layout, blocks

_LEN, _I64 = 2, 1  # protobuf wire types
_DOUBLES = 7  # translation x, y, z; rotation x, y, z, w


@dataclass(frozen=True)
class FrameSeries:
    """One child frame: its parent (the last one given), the rows it appears in, translations and rotations."""

    parent: str
    rows: np.ndarray
    translation: np.ndarray  # (n, 3)
    rotation: np.ndarray  # (n, 4) x, y, z, w


@dataclass(frozen=True)
class _Entries:
    """Transforms as parallel columns: message row, index in the message, (parent, child) pair code, seven doubles."""

    rows: np.ndarray
    index: np.ndarray
    pair: np.ndarray
    pairs: list[tuple[str, str]]  # code -> (parent, child)
    values: np.ndarray  # (n, 7)


def _varint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, at
        shift += 7
        if shift > 63:
            raise ValueError("a varint longer than 10 bytes")


def _doubles(data: bytes, at: int, end: int, count: int, varying: list[tuple[int, int]]) -> list[int]:
    """Offsets of a Vector3's (count 3) or Quaternion's (count 4) doubles, -1 where absent."""
    out = [-1] * count
    while at < end:
        tag, at = _varint(data, at)
        field = tag >> 3
        if tag & 7 != _I64 or not 1 <= field <= count or out[field - 1] >= 0 or at + 8 > end:
            raise ValueError("not a plain Vector3/Quaternion")
        out[field - 1] = at
        varying.append((at, at + 8))
        at += 8
    return out


def _transform(data: bytes, at: int, end: int, varying: list[tuple[int, int]]) -> tuple[str, str, list[int]]:
    names = {2: "", 3: ""}
    doubles = {4: [-1] * 3, 5: [-1] * 4}
    seen: set[int] = set()
    while at < end:
        tag, at = _varint(data, at)
        field = tag >> 3
        if tag & 7 != _LEN or field in seen or not 1 <= field <= 5:
            raise ValueError("not a plain FrameTransform")
        seen.add(field)
        length, at = _varint(data, at)
        stop = at + length
        if stop > end:
            raise ValueError("a field past the end of its message")
        if field == 1:
            varying.append((at, stop))  # the timestamp: replay goes by the MCAP log time
        elif field in names:
            names[field] = data[at:stop].decode("utf-8")
        else:
            doubles[field] = _doubles(data, at, stop, 3 if field == 4 else 4, varying)
        at = stop
    return names[2], names[3], doubles[4] + doubles[5]


def _layout(data: bytes) -> Layout | None:
    frames: list[tuple[str, str]] = []
    offsets: list[int] = []
    varying: list[tuple[int, int]] = []
    at, end = 0, len(data)
    try:
        while at < end:
            tag, at = _varint(data, at)
            if tag != (1 << 3 | _LEN):
                return None
            length, at = _varint(data, at)
            if at + length > end:
                return None
            parent, child, doubles = _transform(data, at, at + length, varying)
            frames.append((parent, child))
            offsets += doubles
            at += length
    except (ValueError, IndexError, UnicodeDecodeError):
        return None
    return Layout(tuple(frames), np.array(offsets, np.int64), tuple(varying))


def _entries(parts: Iterable[tuple[np.ndarray, Sequence[tuple[str, str]], np.ndarray]]) -> _Entries:
    """Entries of (rows, frames of those rows, values rows x 7*frames) groups."""
    codes: dict[tuple[str, str], int] = {}
    rows, index, pair, values = [], [], [], []
    for block_rows, frames, block_values in parts:
        for k, frame in enumerate(frames):
            rows.append(block_rows)
            index.append(np.full(len(block_rows), k))
            pair.append(np.full(len(block_rows), codes.setdefault(frame, len(codes))))
            values.append(block_values[:, _DOUBLES * k:_DOUBLES * (k + 1)])
    if not rows:
        return _Entries(np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0, np.int64), [],
                        np.empty((0, _DOUBLES)))
    return _Entries(np.concatenate(rows), np.concatenate(index), np.concatenate(pair), list(codes),
                    np.concatenate(values))


def _series(entries: _Entries) -> dict[str, FrameSeries]:
    """Per child frame, in order of first appearance (message row, then place in the message)."""
    order = np.lexsort((entries.index, entries.rows))
    child_names = list(dict.fromkeys(child for _parent, child in entries.pairs))
    child_of_pair = np.array([child_names.index(child) for _parent, child in entries.pairs], np.int64)
    child = child_of_pair[entries.pair[order]] if len(order) else np.empty(0, np.int64)
    _, first = np.unique(child, return_index=True)
    out = {}
    for code in child[np.sort(first)].tolist():
        taken = order[child == code]
        values = entries.values[taken]
        parent = entries.pairs[int(entries.pair[taken[-1]])][0]
        out[child_names[code]] = FrameSeries(parent, entries.rows[taken], values[:, :3], values[:, 3:])
    return out


def _message_part(row: int, message: Any) -> tuple[np.ndarray, list[tuple[str, str]], np.ndarray]:
    frames, values = [], []
    for tr in message.transforms:
        t, r = tr.translation, tr.rotation
        frames.append((tr.parent_frame_id, tr.child_frame_id))
        values += [t.x, t.y, t.z, r.x, r.y, r.z, r.w]
    return np.array([row]), frames, np.array([values], np.float64)


def frames_from_messages(messages: Sequence[Any]) -> dict[str, FrameSeries]:
    """Per-frame columns of decoded foxglove.FrameTransforms messages (one per row)."""
    return _series(_entries(_message_part(row, m) for row, m in enumerate(messages)))


def frames_from_payloads(data: list[bytes],
                         decode: Callable[[int], Any | None]) -> tuple[dict[str, FrameSeries], np.ndarray]:
    """Per-frame columns of FrameTransforms payloads, and the rows kept: a row the layout parser leaves is
    `decode(row)`d (None: undecodable, the row is dropped). Rows are renumbered over the kept ones."""
    found, unparsed = blocks(data, _layout)
    parts = [(b.rows, b.key, b.values) for b in found]
    for row in unparsed:
        message = decode(row)
        if message is not None:
            parts.append(_message_part(row, message))
    kept = np.sort(np.concatenate([p[0] for p in parts])) if parts else np.empty(0, np.int64)
    if len(kept) != len(data):
        parts = [(np.searchsorted(kept, rows), frames, values) for rows, frames, values in parts]
    return _series(_entries(parts)), kept


__all__ = ["FrameSeries", "frames_from_messages", "frames_from_payloads"]
