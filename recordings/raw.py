"""A recording read back undecoded: per topic, its times, sequences and payload bytes as columns.

`read_recording` decodes every message into a Python object, which is what a test or a tool
wants of a few topics and what a replay of a whole run cannot afford (tens of thousands of
messages). `read_raw` reads the file the same way (same checks, same salvage, same per-topic
order by log time then sequence) and leaves decoding to the caller, with the reader's decoder of
each channel at hand; `recordings.columns` decodes a topic into numpy columns at once.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# The reader's scan, decoders and salvage note: one reading of the file format, shared on purpose.
from recordings.reader import _decoders, _salvage_note, _scan


@dataclass(frozen=True)
class RawTopic:
    """One topic's messages as stored, in (log time, sequence) order.

    `decoders[which[i]]` decodes `data[i]` (the reader's decoder of its channel; None: no known
    decoder, the bytes are the value); a topic of one channel has `which` None and one decoder.
    """

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    log_time: np.ndarray  # int64 ns
    sequence: np.ndarray  # int64, the control period
    data: list[bytes]
    decoders: tuple[Callable[[bytes], Any] | None, ...]
    which: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.data)


@dataclass(frozen=True)
class RawRecording:
    """A recording read by `read_raw`: topics undecoded, metadata, attachments and the salvage note."""

    path: Path
    topics: dict[str, RawTopic]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    complete: bool  # nothing to note: a complete file, every message on a known channel
    salvage_base: str  # the salvage note without undecodable messages (used when not `complete`)
    recover: bool = False  # read with recover: an undecodable message is skipped (and noted), not an error

    def salvage(self, undecodable: int = 0) -> str | None:
        """What was salvaged, as `Recording.salvage` says it, given how many messages did not decode."""
        if self.complete and not undecodable:
            return None
        return self.salvage_base + (f"; {undecodable} undecodable messages skipped" if undecodable else "")


def read_raw(path: str | os.PathLike[str], *, recover: bool = False) -> RawRecording:
    """Read a recording without decoding its messages (RecordingError as `read_recording` raises it)."""
    path = Path(path)
    scan = _scan(path, recover)
    decoders = _decoders(scan)
    batches = [batch for batch in scan.batches if len(batch)]
    channel_id = np.concatenate([b.channel_id for b in batches]) if batches else np.empty(0, np.uint16)
    known = np.isin(channel_id, np.fromiter(scan.channels, np.int64, len(scan.channels)))
    orphans = int(len(channel_id) - known.sum())
    data = [payload for batch in batches for payload in batch.data]
    topic_of: dict[str, int] = {}
    topic_index = np.zeros(65536, np.int64)  # channel id -> topic number
    for cid in sorted(scan.channels):
        topic_index[cid] = topic_of.setdefault(scan.channels[cid].topic, len(topic_of))
    topic = np.where(known, topic_index[channel_id.astype(np.int64)], -1)
    sequence = np.concatenate([b.sequence for b in batches]).astype(np.int64) if batches else np.empty(0, np.int64)
    log_time = np.concatenate([b.log_time for b in batches]) if batches else np.empty(0, np.uint64)
    order = np.lexsort((sequence, log_time, topic))  # stable: file order among equal (log time, sequence)
    log_time = log_time.astype(np.int64)  # the timelines' type (a time past 2**63 ns, 292 years, wraps)
    order = order[topic[order] >= 0]
    bounds = np.searchsorted(topic[order], np.arange(len(topic_of) + 1))
    sorted_data = [data[i] for i in order.tolist()]
    topics = {}
    for name, k in topic_of.items():
        rows = order[bounds[k]:bounds[k + 1]]
        if len(rows):
            ids = [cid for cid in sorted(scan.channels) if scan.channels[cid].topic == name]
            topics[name] = _topic(name, ids, channel_id[rows], log_time[rows], sequence[rows],
                                  sorted_data[bounds[k]:bounds[k + 1]], scan, decoders)
    metadata = {record.name: dict(record.metadata) for record in scan.metadata}
    attachments = {record.name: bytes(record.data) for record in scan.attachments}
    complete = scan.complete and not scan.notes and not orphans
    return RawRecording(path, topics, metadata, attachments, complete, _salvage_note(scan, metadata, orphans, 0),
                        recover)


def _topic(topic: str, ids: list[int], channel_id: np.ndarray, log_time: np.ndarray, sequence: np.ndarray,
           data: list[bytes], scan: Any, decoders: dict[int, Callable[[bytes], Any] | None]) -> RawTopic:
    present = [cid for cid in ids if np.any(channel_id == cid)]
    which = None
    if len(present) > 1:
        which = np.searchsorted(np.array(present), channel_id.astype(np.int64))
    channel = scan.channels[present[0]]
    schema = scan.schemas.get(channel.schema_id)
    return RawTopic(topic, schema.name if schema else "", schema.encoding if schema else "", channel.message_encoding,
                    log_time, sequence, data, tuple(decoders[i] for i in present), which)


__all__ = ["RawRecording", "RawTopic", "read_raw"]
