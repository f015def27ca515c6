"""The records inside an MCAP chunk, split with a few struct calls per message.

mcap's `breakup_chunk` parses every record through a Python data stream (a dozen calls per
message); a recording of a two-minute run has some 60 000 messages, and that was most of the
time reading one took. `split_chunk` does what it does (decompress, check the CRC, return the
Schema, Channel and Message records in order, skip unknown records) with `struct.unpack_from`
on the decompressed bytes for the messages; the few schema and channel records still go
through mcap's own record parsers. Damage raises, as `breakup_chunk` does.
"""

from __future__ import annotations

import struct
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import get_chunk_data_stream

_RECORD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")  # both at once: most records of a chunk are messages


def _records(chunk: Chunk) -> bytes:
    """The chunk's decompressed records, CRC checked (mcap's own decompression and check)."""
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(length)
    if len(data) != length:
        raise McapError("a chunk shorter than its uncompressed size")
    return data


def split_chunk(chunk: Chunk) -> list[Any]:
    """The Schema, Channel and Message records of `chunk`, in order (what `mcap.stream_reader.breakup_chunk`
    returns with validate_crc=True)."""
    data = _records(chunk)
    out: list[Any] = []
    at, end = 0, len(data)
    message_opcode, header_size = Opcode.MESSAGE, _MESSAGE_RECORD.size
    unpack_message, unpack_record = _MESSAGE_RECORD.unpack_from, _RECORD.unpack_from
    while at < end:
        if at + header_size <= end and data[at] == message_opcode:
            _op, length, channel_id, sequence, log_time, publish_time = unpack_message(data, at)
            body_end = at + 9 + length
            if length < _MESSAGE.size or body_end > end:
                raise EndOfFile("a message record runs past the end of its chunk")
            out.append(Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                               publish_time=publish_time, data=data[at + header_size:body_end]))
            at = body_end
            continue
        opcode, length = unpack_record(data, at)
        body, at = at + 9, at + 9 + length
        if at > end:
            raise EndOfFile("a record runs past the end of its chunk")
        if opcode == Opcode.SCHEMA:
            out.append(Schema.read(ReadDataStream(_Bytes(data[body:at]))))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(ReadDataStream(_Bytes(data[body:at]))))
        elif opcode == message_opcode:  # too short for a message header, as mcap's parser finds too
            raise EndOfFile("a message record shorter than its header")
    return out


class _Bytes:
    """The minimal readable stream mcap's record parsers need, over one record's bytes."""

    def __init__(self, data: bytes) -> None:
        self._data, self._at = data, 0

    def read(self, n: int) -> bytes:
        out = self._data[self._at:self._at + n]
        self._at += len(out)
        return out


__all__ = ["split_chunk"]
