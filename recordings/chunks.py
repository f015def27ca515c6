"""The records inside an MCAP chunk, its messages split out as columns.

mcap's `breakup_chunk` parses every record through a Python data stream (a dozen calls per
message, one `Message` object each); a recording of a two-minute run has some 60 000 messages,
and that was most of the time reading one took. `split_chunk` does what it does (decompress,
check the CRC, find the Schema, Channel and Message records in order, skip unknown records) with
one `struct` call per record to walk the lengths, then reads every message header at once with
numpy: a `MessageBatch` of channel ids, sequences, times and payload bytes. The few schema and
channel records still go through mcap's own parsers. Damage raises, as `breakup_chunk` does.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import get_chunk_data_stream

_LENGTH = struct.Struct("<Q")
#: opcode, record length, channel id, sequence, log time, publish time: a message record's first 31 bytes
_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel_id", "<u2"), ("sequence", "<u4"),
                    ("log_time", "<u8"), ("publish_time", "<u8")])
_MESSAGE_FIELDS = 2 + 4 + 8 + 8


@dataclass(frozen=True)
class MessageBatch:
    """Message records as columns, in file order: channel ids, sequences, log and publish times [ns], payloads."""

    channel_id: np.ndarray
    sequence: np.ndarray
    log_time: np.ndarray
    publish_time: np.ndarray
    data: list[bytes]

    def __len__(self) -> int:
        return len(self.data)

    def messages(self) -> list[Message]:
        """The batch as mcap `Message` records."""
        return [Message(channel_id=c, sequence=s, log_time=t, publish_time=p, data=d) for c, s, t, p, d in zip(
            self.channel_id.tolist(), self.sequence.tolist(), self.log_time.tolist(), self.publish_time.tolist(),
            self.data, strict=True)]

    @staticmethod
    def of(messages: Sequence[Message]) -> MessageBatch:
        """A batch of mcap `Message` records."""
        def column(name: str, dtype: str) -> np.ndarray:
            return np.array([getattr(m, name) for m in messages], dtype=dtype)

        return MessageBatch(column("channel_id", "u2"), column("sequence", "u4"), column("log_time", "u8"),
                            column("publish_time", "u8"), [bytes(m.data) for m in messages])


def _records(chunk: Chunk) -> bytes:
    """The chunk's decompressed records, CRC checked (mcap's own decompression and check)."""
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(length)
    if len(data) != length:
        raise McapError("a chunk shorter than its uncompressed size")
    return data


def _parse(record: type[Schema] | type[Channel], data: bytes) -> Any:
    return record.read(ReadDataStream(_Bytes(data)))


def split_chunk(chunk: Chunk) -> tuple[MessageBatch, list[Any]]:
    """The messages of `chunk` as a batch, and its Schema and Channel records (in order)."""
    data = _records(chunk)
    starts: list[int] = []
    others: list[Any] = []
    at, end = 0, len(data)
    unpack, message = _LENGTH.unpack_from, Opcode.MESSAGE
    while at < end:
        if at + 9 > end:
            raise EndOfFile("a record header runs past the end of its chunk")
        opcode = data[at]
        body, at = at + 9, at + 9 + unpack(data, at + 1)[0]
        if at > end:
            raise EndOfFile("a record runs past the end of its chunk")
        if opcode == message:
            if at - body < _MESSAGE_FIELDS:
                raise EndOfFile("a message record shorter than its header")
            starts.append(body - 9)
        elif opcode == Opcode.SCHEMA:
            others.append(_parse(Schema, data[body:at]))
        elif opcode == Opcode.CHANNEL:
            others.append(_parse(Channel, data[body:at]))
    offsets = np.array(starts, np.int64)
    headers = np.frombuffer(data, np.uint8)[offsets[:, None] + np.arange(_HEADER.itemsize)].view(_HEADER)[:, 0]
    first = offsets + _HEADER.itemsize
    last = offsets + 9 + headers["length"].astype(np.int64)
    payloads = [data[a:b] for a, b in zip(first.tolist(), last.tolist(), strict=True)]
    return MessageBatch(headers["channel_id"], headers["sequence"], headers["log_time"], headers["publish_time"],
                        payloads), others


class _Bytes:
    """The minimal readable stream mcap's record parsers need, over one record's bytes."""

    def __init__(self, data: bytes) -> None:
        self._data, self._at = data, 0

    def read(self, n: int) -> bytes:
        out = self._data[self._at:self._at + n]
        self._at += len(out)
        return out


__all__ = ["MessageBatch", "split_chunk"]
