"""What replay logs of each topic, as columns: stamps, joint positions, controller arrays, decoded messages.

Two sources give the same columns. `from_messages` takes decoded messages (what `read_recording`
returns, or a hand-made replay Session); `from_raw` takes a `recordings.raw.RawRecording` and
decodes the CDR joint-state and controller channels in bulk (`recordings.cdr_columns`), the
protobuf ones (images, frames, events) message by message with the reader's decoders. A topic is
classified by its first decoded message, as before: a foxglove image, frame list or log by its
protobuf type; a joint state by `name` and `position`; a controller array by `layout` and `data`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from recordings.bulk import Block
from recordings.cdr_columns import float64_array_blocks, joint_state_blocks
from recordings.errors import RecordingError
from recordings.raw import RawRecording, RawTopic
from recordings.schemas import FLOAT64_MULTI_ARRAY, JOINT_STATE
from recordings.tf_columns import FrameSeries, frames_from_messages, frames_from_payloads

KINDS = ("image", "joints", "controller", "tf", "log", "other")


class Stamped(Protocol):
    """A decoded message with its run-clock time [ns] and control period (replay's `Message`)."""

    log_time: int
    sequence: int
    data: Any


@dataclass(frozen=True)
class Stamps:
    """Per-row timeline values: the control period (MCAP sequence) and the run clock [ns] (MCAP log time)."""

    period: np.ndarray
    time_ns: np.ndarray

    def __len__(self) -> int:
        return len(self.period)

    def take(self, rows: np.ndarray) -> Stamps:
        """The stamps of some rows."""
        return Stamps(self.period[rows], self.time_ns[rows])


@dataclass(frozen=True)
class JointColumns:
    """A joint-state topic: blocks of rows sharing their names (key) and position count (values' columns)."""

    stamps: Stamps
    blocks: list[Block]

    def names(self) -> list[str]:
        """The joint names in order of first appearance (a name twice in one message appears twice, as before)."""
        order: list[str] = []
        for block in sorted(self.blocks, key=lambda b: int(b.rows[0])):
            order += [n for n in block.key if n not in order]
        return order


@dataclass(frozen=True)
class ArrayColumns:
    """A controller topic: its first message's labels and every row's values, NaN padded to the longest row."""

    stamps: Stamps
    labels: list[str]
    values: np.ndarray


@dataclass(frozen=True)
class FrameColumns:
    """A /tf topic: per child frame (in order of first appearance) its parent, rows and poses."""

    stamps: Stamps
    frames: dict[str, FrameSeries]


@dataclass(frozen=True)
class MessageColumns:
    """A topic replayed message by message (images, frames, events, anything else): stamps and decoded values."""

    stamps: Stamps
    messages: list[Any]


@dataclass
class Columns:
    """A session's non-empty topics by kind (topics in name order), how many messages and their time span."""

    kinds: dict[str, list[tuple[str, Any]]] = field(default_factory=lambda: {k: [] for k in KINDS})
    messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def duration_s(self) -> float:
        """Log-time span of the replayed messages, seconds."""
        return 0.0 if self.first_ns is None or self.last_ns is None else (self.last_ns - self.first_ns) / 1e9

    def add(self, kind: str, topic: str, columns: Any, stamps: Stamps) -> None:
        """Add one topic's columns, counting its rows and their times."""
        self.kinds[kind].append((topic, columns))
        self.messages += len(stamps)
        if len(stamps):
            first, last = int(stamps.time_ns.min()), int(stamps.time_ns.max())
            self.first_ns = first if self.first_ns is None else min(self.first_ns, first)
            self.last_ns = last if self.last_ns is None else max(self.last_ns, last)


def labels_of(label: str) -> list[str]:
    """A Float64MultiArray label ("e_u,e_v,norm") as series names."""
    return [s.strip() for s in label.split(",") if s.strip()]


def _first_label(data: Any) -> str:
    dims = list(getattr(getattr(data, "layout", None), "dim", []) or [])
    return dims[0].label if dims else ""


def kind_of(data: Any) -> str:
    """Which replay kind a decoded message is (see the module docstring)."""
    descriptor = getattr(data, "DESCRIPTOR", None)
    name = descriptor.full_name if descriptor is not None else type(data).__name__
    if name == "foxglove.CompressedImage":
        return "image"
    if name == "foxglove.FrameTransforms":
        return "tf"
    if name == "foxglove.Log":
        return "log"
    if hasattr(data, "position") and hasattr(data, "name"):
        return "joints"
    if hasattr(data, "layout") and hasattr(data, "data"):
        return "controller"
    return "other"


def _array(values: Sequence[float]) -> np.ndarray:
    return np.array(values, dtype=np.float64).reshape(1, -1)


def _joint_block(rows: list[int], names: tuple[str, ...], positions: list[np.ndarray]) -> Block:
    return Block(np.array(rows, np.int64), names, np.vstack(positions) if positions else np.empty((0, 0)))


def _joints_from_values(stamps: Stamps, values: Sequence[Any]) -> JointColumns:
    groups: dict[tuple[tuple[str, ...], int], tuple[list[int], list[np.ndarray]]] = {}
    for row, data in enumerate(values):
        positions = _array(data.position)
        rows, arrays = groups.setdefault((tuple(data.name), positions.shape[1]), ([], []))
        rows.append(row)
        arrays.append(positions)
    return JointColumns(stamps, [_joint_block(rows, key[0], arrays) for key, (rows, arrays) in groups.items()])


def _padded(blocks: Sequence[Block], rows: int) -> np.ndarray:
    width = max((b.values.shape[1] for b in blocks), default=0)
    out = np.full((rows, width), np.nan)
    for block in blocks:
        out[block.rows, :block.values.shape[1]] = block.values
    return out


def _arrays_from_values(stamps: Stamps, values: Sequence[Any]) -> ArrayColumns:
    blocks = [Block(np.array([row]), "", _array(list(data.data))) for row, data in enumerate(values)]
    return ArrayColumns(stamps, labels_of(_first_label(values[0])), _padded(blocks, len(values)))


def _columns_of(kind: str, stamps: Stamps, values: list[Any]) -> Any:
    if kind == "joints":
        return _joints_from_values(stamps, values)
    if kind == "controller":
        return _arrays_from_values(stamps, values)
    if kind == "tf":
        return FrameColumns(stamps, frames_from_messages(values))
    return MessageColumns(stamps, values)


def from_messages(topics: dict[str, Sequence[Stamped]]) -> Columns:
    """Columns of decoded messages per topic (each topic in log-time order)."""
    out = Columns()
    for topic, msgs in sorted(topics.items()):
        if not msgs:
            continue
        n = len(msgs)
        stamps = Stamps(np.fromiter((m.sequence for m in msgs), np.int64, n),
                        np.fromiter((m.log_time for m in msgs), np.int64, n))
        kind = kind_of(msgs[0].data)
        out.add(kind, topic, _columns_of(kind, stamps, [m.data for m in msgs]), stamps)
    return out


class _Decoding:
    """Decodes raw rows with the reader's decoders; an undecodable message raises, or (recover) is counted."""

    def __init__(self, path: Path, recover: bool) -> None:
        self.path, self.recover, self.undecodable = path, recover, 0

    def value(self, raw: RawTopic, i: int) -> Any | None:
        """Row `i` decoded, or None if it does not decode (recover)."""
        ok, value = self.row(raw, i)
        return value if ok else None

    def row(self, raw: RawTopic, i: int) -> tuple[bool, Any]:
        decode = raw.decoders[0 if raw.which is None else int(raw.which[i])]
        if decode is None:
            return True, raw.data[i]
        try:
            return True, decode(raw.data[i])
        except Exception as exc:
            if not self.recover:
                raise RecordingError(f"{self.path}: message {int(raw.sequence[i])} on {raw.topic} does not decode: "
                                     f"{type(exc).__name__}") from None
            self.undecodable += 1
            return False, None


def _bulk(raw: RawTopic, decoding: _Decoding, split: Callable[[list[bytes]], tuple[list[Block], list[int]]],
          generic: Callable[[int, Any], Block]) -> tuple[list[Block], np.ndarray]:
    """Blocks of a CDR topic (rows renumbered over the decodable ones) and the decodable rows."""
    blocks, unparsed = split(raw.data)
    for i in unparsed:  # what the bulk parser could not read goes through the generic decoder
        ok, value = decoding.row(raw, i)
        if ok:
            blocks.append(generic(i, value))
    kept = np.sort(np.concatenate([b.rows for b in blocks])) if blocks else np.empty(0, np.int64)
    if len(kept) != len(raw):
        blocks = [Block(np.searchsorted(kept, b.rows), b.key, b.values) for b in blocks]
    return blocks, kept


def _raw_joints(raw: RawTopic, decoding: _Decoding) -> tuple[JointColumns, Stamps]:
    blocks, kept = _bulk(raw, decoding, joint_state_blocks,
                         lambda i, v: Block(np.array([i]), tuple(v.name), _array(v.position)))
    stamps = Stamps(raw.sequence, raw.log_time).take(kept)
    return JointColumns(stamps, blocks), stamps


def _raw_arrays(raw: RawTopic, decoding: _Decoding) -> tuple[ArrayColumns, Stamps]:
    blocks, kept = _bulk(raw, decoding, float64_array_blocks,
                         lambda i, v: Block(np.array([i]), _first_label(v), _array(list(v.data))))
    stamps = Stamps(raw.sequence, raw.log_time).take(kept)
    first = min(blocks, key=lambda b: int(b.rows[0])) if blocks else None
    return ArrayColumns(stamps, labels_of(first.key) if first else [], _padded(blocks, len(kept))), stamps


def _raw_frames(raw: RawTopic, decoding: _Decoding) -> tuple[FrameColumns, Stamps]:
    frames, kept = frames_from_payloads(raw.data, lambda i: decoding.value(raw, i))
    stamps = Stamps(raw.sequence, raw.log_time).take(kept)
    return FrameColumns(stamps, frames), stamps


#: (schema encoding, message encoding, schema name) -> kind and bulk decoder of the channels decoded in bulk
_BULK = {("ros2msg", "cdr", JOINT_STATE): ("joints", _raw_joints),
         ("ros2msg", "cdr", FLOAT64_MULTI_ARRAY): ("controller", _raw_arrays),
         ("protobuf", "protobuf", "foxglove.FrameTransforms"): ("tf", _raw_frames)}


def from_raw(recording: RawRecording, recover: bool = False) -> tuple[Columns, int]:
    """Columns of an undecoded recording, and how many messages did not decode (recover; else that raises)."""
    out = Columns()
    decoding = _Decoding(recording.path, recover)
    for topic, raw in sorted(recording.topics.items()):
        bulk = _BULK.get((raw.schema_encoding, raw.message_encoding, raw.schema_name))
        if bulk is not None and raw.which is None and raw.decoders[0] is not None:
            kind, decode = bulk
            columns, stamps = decode(raw, decoding)
        else:
            rows, values = [], []
            for i in range(len(raw)):
                ok, value = decoding.row(raw, i)
                if ok:
                    rows.append(i)
                    values.append(value)
            if not values:
                continue
            stamps = Stamps(raw.sequence, raw.log_time).take(np.array(rows, np.int64))
            kind = kind_of(values[0])
            columns = _columns_of(kind, stamps, values)
        if len(stamps):
            out.add(kind, topic, columns, stamps)
    return out, decoding.undecodable


__all__ = ["KINDS", "ArrayColumns", "Columns", "FrameColumns", "JointColumns", "MessageColumns", "Stamps",
           "from_messages", "from_raw", "kind_of", "labels_of"]
