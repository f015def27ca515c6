"""Reading a bench recording back: decoded messages per topic, metadata, attachments, salvage.

A complete file is read with the seeking reader (through its summary section). A file without a
valid summary (the writer was killed) is read sequentially with mcap's `StreamReader`, the
machinery under its non-seeking reader, in file order (no log-time sort): every complete chunk
is kept, a damaged chunk is skipped, and reading stops at the truncated tail. The result says
what was salvaged in `Recording.salvage` (None for a complete file).

`recover_recording` rewrites whatever could be read as a clean, complete MCAP file.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from recordings.chunks import MessageBatch, split_chunk
from recordings.errors import RecordingError
from recordings.recorder import LIBRARY

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, summary CRC


@dataclass(frozen=True)
class RecordedMessage:
    """One message read back: its topic, times (ns), sequence (= control period) and decoded value."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    message: Any

    @property
    def t(self) -> float:
        """Log time in seconds (the run's clock)."""
        return self.log_time_ns / 1e9


@dataclass(frozen=True)
class ChannelInfo:
    """One channel: topic, schema and encodings, and its messages' count and time span (ns)."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    count: int
    first_time_ns: int
    last_time_ns: int

    @property
    def rate_hz(self) -> float:
        """Mean message rate: (count - 1) / span; 0 with fewer than two messages or no span."""
        span = self.last_time_ns - self.first_time_ns
        return (self.count - 1) / (span / 1e9) if self.count > 1 and span > 0 else 0.0


@dataclass
class Recording:
    """A recording read back (see `read_recording`)."""

    path: Path
    profile: str
    library: str
    channels: dict[str, ChannelInfo]
    messages: dict[str, list[RecordedMessage]]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    start_ns: int
    end_ns: int
    salvage: str | None = None
    undecodable: int = 0

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {topic: info.count for topic, info in self.channels.items()}

    @property
    def rates(self) -> dict[str, float]:
        """Mean rate per topic, Hz."""
        return {topic: info.rate_hz for topic, info in self.channels.items()}

    @property
    def duration_s(self) -> float:
        """Log-time span of all messages, seconds."""
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def message_count(self) -> int:
        """Messages in the file (all topics)."""
        return sum(info.count for info in self.channels.values())

    @property
    def run(self) -> dict[str, str]:
        """The "run" metadata record (empty if absent)."""
        return self.metadata.get("run", {})

    @property
    def summary(self) -> dict[str, str] | None:
        """The "summary" metadata record the recorder writes on close (None if it never closed)."""
        return self.metadata.get("summary")

    def text(self, attachment: str) -> str:
        """An attachment as text (UTF-8)."""
        return self.attachments[attachment].decode("utf-8", errors="replace")


@dataclass
class _Scan:
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    batches: list[MessageBatch] = field(default_factory=list)  # the messages, in file order
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = True
    chunks: int = 0
    notes: list[str] = field(default_factory=list)
    stopped: str | None = None

    @property
    def message_count(self) -> int:
        return sum(len(batch) for batch in self.batches)

    @property
    def messages(self) -> list[Message]:
        """Every message as an mcap `Message` record, in file order."""
        return [message for batch in self.batches for message in batch.messages()]


def _open_checked(path: Path) -> int:
    """Size of the file, or a RecordingError if it is missing or not MCAP."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            magic = f.read(len(_MAGIC))
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RecordingError(f"{path}: is a directory, not an MCAP file") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise RecordingError(f"{path}: empty file (0 bytes), not an MCAP file")
    if magic != _MAGIC:
        raise RecordingError(f"{path}: not an MCAP file")
    return size


def _summary_intact(f: io.BufferedReader, size: int) -> bool:
    """The footer's summary CRC checks out (or is 0: none written). mcap's readers do not check it, and
    the summary holds the schemas and channels the seeking read decodes with."""
    if size < 2 * MAGIC_SIZE + _FOOTER_RECORD:
        return False
    footer_at = size - MAGIC_SIZE - _FOOTER_RECORD
    f.seek(footer_at)
    footer = f.read(_FOOTER_RECORD)
    (summary_start,), (crc,) = struct.unpack_from("<Q", footer, 9), struct.unpack_from("<I", footer, 25)
    if crc == 0:
        return True
    begin = summary_start or footer_at
    if not MAGIC_SIZE <= begin <= footer_at:
        return False
    f.seek(begin)
    return zlib.crc32(f.read(size - MAGIC_SIZE - 4 - begin)) == crc


def _ours(header: Header | None) -> bool:
    """The file was written by this project's Recorder, which always writes attachment CRCs."""
    return header is not None and header.library.startswith(f"{LIBRARY} ")


def _attachment_intact(f: io.BufferedReader, offset: int, strict: bool) -> bool:
    """The CRC of the attachment record at `offset` checks out; mcap's readers skip it. A CRC of 0 means none
    was written, except (`strict`) in a file of the Recorder's, where it is damage (a zero-filled block)."""
    f.seek(offset)
    head = f.read(9)
    if len(head) < 9:
        return False
    (length,) = struct.unpack_from("<Q", head, 1)
    content = f.read(length)
    if len(content) != length or length < 4:
        return False
    crc = int.from_bytes(content[-4:], "little")
    return (crc == 0 and not strict) or zlib.crc32(content[:-4]) == crc


def _scan_complete(path: Path, size: int) -> _Scan | None:
    """The file through its summary section, or None if it has none (truncated) or it fails."""
    if size < 2 * MAGIC_SIZE + 40:
        return None
    try:
        with open(path, "rb") as f:
            if not _summary_intact(f, size):
                return None
            reader = SeekingReader(f, validate_crcs=True, record_size_limit=size)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            strict = _ours(reader.get_header())
            if not all(_attachment_intact(f, index.offset, strict) for index in summary.attachment_indexes):
                return None
            scan = _Scan(header=reader.get_header(), schemas=dict(summary.schemas),
                         channels=dict(summary.channels), chunks=len(summary.chunk_indexes))
            scan.batches = [MessageBatch.of([message for _, _, message in reader.iter_messages(log_time_order=False)])]
            scan.metadata = list(reader.iter_metadata())
            scan.attachments = list(reader.iter_attachments())
    except Exception:  # any failure of the indexed path: read the file sequentially instead
        return None
    if scan.message_count != summary.statistics.message_count:
        return None
    return scan


class _BoundedReads:
    """A file whose read(n) never asks for more than what is left of it.

    mcap's records read their inner length fields (a chunk's data length, a string's length) as
    given, and BufferedReader.read(n) allocates n bytes before reading: a damaged length of
    2**40 would allocate that much. Capped, memory stays within the file's size.
    """

    def __init__(self, f: io.BufferedReader, size: int) -> None:
        self._f, self._left = f, max(0, size - f.tell())  # counted here: a tell() per read is a system call

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(self._left if n is None or n < 0 else min(n, self._left))
        self._left -= len(data)
        return data


class _SkippedIndex:
    """A message index record, read past unparsed."""


class _StreamReader(StreamReader):
    """mcap's StreamReader, its message index records read past without parsing their entries.

    Nothing here uses message indexes, and parsing their one entry per message was half the time
    of reading a file. The same bytes are consumed as mcap's `MessageIndex.read` would (its own
    records length, whole 16-byte entries), so a damaged index stops or passes the read as before.
    """

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode != Opcode.MESSAGE_INDEX:
            return super()._read_record(opcode, length)
        self._stream.read(2)  # channel id
        entries = -(-self._stream.read4() // 16) * 16
        if len(self._stream.read(entries)) != entries:
            raise EndOfFile()
        return _SkippedIndex()


def _scan_stream(path: Path, size: int) -> _Scan:
    """Every record that can be read in file order; stops at the first unreadable record.

    StreamReader(emit_chunks=True) + split_chunk rather than NonSeekingReader: the latter stops
    at the first damaged chunk; taking chunks one by one lets the salvage skip it and read on. What
    no CRC vouches for is not taken as data: an attachment whose CRC fails; the summary section's
    schemas and channels (after DataEnd) unless the footer's summary CRC checks out; a footer that
    is not at the end; and, in a file of the Recorder's (which writes every message, schema and
    channel inside a chunk), a message, schema or channel outside any chunk. A complete-looking
    scan with other counts of messages, attachments or metadata than the summary's (a record whose
    opcode was damaged is skipped by mcap as an unknown record) is noted too.
    """
    scan = _Scan(complete=False)
    summary: list[Any] | None = None  # None until DataEnd: then the summary section's records
    with open(path, "rb") as f:
        reader = _StreamReader(_BoundedReads(f, size), emit_chunks=True, validate_crcs=False,
                               record_size_limit=size)
        records = reader.records
        offset = MAGIC_SIZE
        while True:
            start = offset
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # EndOfFile at the truncated tail, or a damaged record
                reason = "end of file inside a record" if type(exc).__name__ == "EndOfFile" else (
                    f"{type(exc).__name__}: {exc}")
                scan.stopped = f"byte {offset} of {size} ({reason})"
                break
            offset = f.tell()
            if isinstance(record, Footer):
                _footer(scan, summary or [], f, size, start, offset)
                break
            if isinstance(record, Chunk):
                _chunk(scan, record, offset)
            elif isinstance(record, DataEnd):
                summary = []
            elif summary is not None:
                if isinstance(record, Schema | Channel | Statistics):
                    summary.append(record)
            elif isinstance(record, Attachment) and not _attachment_intact(f, start, _ours(scan.header)):
                scan.notes.append(f"skipped a damaged attachment ending at byte {offset} (CRC)")
            elif isinstance(record, Message | Schema | Channel) and _ours(scan.header):
                scan.notes.append(f"skipped a {type(record).__name__.lower()} record outside any chunk at byte "
                                  f"{start} (the recorder writes none)")
            else:
                _take(scan, record)
            f.seek(offset)
    return scan


def _chunk(scan: _Scan, chunk: Chunk, end: int) -> None:
    try:
        batch, others = split_chunk(chunk)
    except Exception as exc:
        scan.notes.append(f"skipped a damaged chunk ending at byte {end} ({type(exc).__name__})")
        return
    scan.chunks += 1
    scan.batches.append(batch)
    for item in others:
        _take(scan, item)


def _footer(scan: _Scan, summary: list[Any], f: io.BufferedReader, size: int, start: int, end: int) -> None:
    """The footer ends the scan: complete if it is the file's; the summary's records used if its CRC checks out."""
    if end != size - MAGIC_SIZE:
        scan.notes.append(f"a footer record at byte {start}, not at the end of the file: stopped there")
        return
    scan.complete = True
    if not summary:
        return
    if not _summary_intact(f, size):
        scan.notes.append("the summary section is damaged (its CRC fails): its schemas and channels are not used")
        return
    for item in summary:
        if not isinstance(item, Statistics):
            _take(scan, item)
            continue
        for what, counted, found in (("messages", item.message_count, scan.message_count),
                                     ("attachments", item.attachment_count, len(scan.attachments)),
                                     ("metadata records", item.metadata_count, len(scan.metadata))):
            if counted != found:
                scan.notes.append(f"the summary counts {counted} {what}, the file holds {found}")


def _take(scan: _Scan, record: Any) -> None:
    if isinstance(record, Header):
        scan.header = record
    elif isinstance(record, Schema):
        scan.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        scan.channels.setdefault(record.id, record)
    elif isinstance(record, Message):
        scan.batches.append(MessageBatch.of([record]))
    elif isinstance(record, Metadata):
        scan.metadata.append(record)
    elif isinstance(record, Attachment):
        scan.attachments.append(record)


def _scan(path: Path, recover: bool) -> _Scan:
    size = _open_checked(path)
    scan = _scan_complete(path, size)
    if scan is not None:
        return scan
    scan = _scan_stream(path, size)
    if scan.complete and not scan.notes:
        return scan
    if not recover:
        where = scan.stopped or "; ".join(scan.notes) or "no summary section"
        raise RecordingError(f"{path}: truncated or damaged recording (stopped at {where}); "
                             "read it with recover (`hil recover`, `hil replay --recover`)")
    return scan


def _decoders(scan: _Scan) -> dict[int, Callable[[bytes], Any] | None]:
    factories = (ProtobufDecoderFactory(), Ros2DecoderFactory())
    out: dict[int, Callable[[bytes], Any] | None] = {}
    for channel_id, channel in scan.channels.items():
        schema = scan.schemas.get(channel.schema_id)
        decoder = None
        for factory in factories:
            try:
                # mcap_ros2's vendored msg parser prints "Error with: ..." on a damaged schema
                with contextlib.redirect_stderr(io.StringIO()):
                    decoder = factory.decoder_for(channel.message_encoding, schema)
            except Exception:
                decoder = None
            if decoder is not None:
                break
        out[channel_id] = decoder
    return out


def read_recording(path: str | os.PathLike[str], *, recover: bool = False,
                   topics: Iterable[str] | None = None) -> Recording:
    """Read a recording: messages decoded per topic (only `topics`, if given), metadata, attachments.

    A truncated or damaged file raises RecordingError unless `recover`, which salvages every
    complete chunk and describes the loss in `Recording.salvage`. Messages of a channel with no
    known decoder are kept as bytes.
    """
    path = Path(path)
    scan = _scan(path, recover)
    wanted = None if topics is None else set(topics)
    decoders = _decoders(scan)
    messages: dict[str, list[RecordedMessage]] = {}
    spans: dict[int, list[int]] = {}
    orphans = undecodable = 0
    for record in scan.messages:
        channel = scan.channels.get(record.channel_id)
        if channel is None:
            orphans += 1
            continue
        span = spans.get(record.channel_id)
        if span is None:
            spans[record.channel_id] = [1, record.log_time, record.log_time]
        else:
            span[0] += 1
            span[1] = min(span[1], record.log_time)
            span[2] = max(span[2], record.log_time)
        if wanted is not None and channel.topic not in wanted:
            continue
        decoder = decoders[record.channel_id]
        try:
            value = decoder(record.data) if decoder is not None else record.data
        except Exception as exc:
            if not recover:
                raise RecordingError(f"{path}: message {record.sequence} on {channel.topic} does not decode: "
                                     f"{type(exc).__name__}") from None
            undecodable += 1
            continue
        messages.setdefault(channel.topic, []).append(
            RecordedMessage(channel.topic, record.log_time, record.publish_time, record.sequence, value))
    for topic_messages in messages.values():
        topic_messages.sort(key=lambda m: (m.log_time_ns, m.sequence))
    channels: dict[str, ChannelInfo] = {}
    for channel_id, (count, first, last) in sorted(spans.items()):
        channel = scan.channels[channel_id]
        schema = scan.schemas.get(channel.schema_id)
        known = channels.get(channel.topic)
        if known is not None:
            count, first, last = count + known.count, min(first, known.first_time_ns), max(last, known.last_time_ns)
        channels[channel.topic] = ChannelInfo(channel.topic, schema.name if schema else "",
                                              schema.encoding if schema else "", channel.message_encoding,
                                              count, first, last)
    start = min((info.first_time_ns for info in channels.values()), default=0)
    end = max((info.last_time_ns for info in channels.values()), default=0)
    metadata = {record.name: dict(record.metadata) for record in scan.metadata}
    attachments = {record.name: bytes(record.data) for record in scan.attachments}
    salvage = None
    if not scan.complete or scan.notes or orphans or undecodable:
        salvage = _salvage_note(scan, metadata, orphans, undecodable)
    header = scan.header
    return Recording(path=path, profile=header.profile if header else "", library=header.library if header else "",
                     channels=channels, messages=messages, metadata=metadata, attachments=attachments,
                     start_ns=start, end_ns=end, salvage=salvage, undecodable=undecodable)


def _salvage_note(scan: _Scan, metadata: dict[str, dict[str, str]], orphans: int, undecodable: int) -> str:
    parts = []
    batches = [batch for batch in scan.batches if len(batch)]
    if batches:
        first = min(int(batch.log_time.min()) for batch in batches) / 1e9
        last = max(int(batch.log_time.max()) for batch in batches) / 1e9
        last_period = max(int(batch.sequence.max()) for batch in batches)
        parts.append(f"recovered {scan.message_count} messages in {scan.chunks} complete chunks "
                     f"(log time {first:.3f}-{last:.3f} s, up to period {last_period})")
    else:
        parts.append("recovered no messages")
    if not scan.complete:
        parts.append(f"stopped at {scan.stopped}" if scan.stopped else "no footer")
    parts.extend(scan.notes)
    if "summary" not in metadata:
        parts.append("no summary record (the writer did not close the file)")
    if orphans:
        parts.append(f"{orphans} messages of unknown channels skipped")
    if undecodable:
        parts.append(f"{undecodable} undecodable messages skipped")
    return "; ".join(parts)


@dataclass(frozen=True)
class RecoveryReport:
    """What `recover_recording` wrote."""

    source: Path
    destination: Path
    messages: int
    channels: int
    metadata: int
    attachments: int
    salvage: str | None

    def __str__(self) -> str:
        what = self.salvage or "the source was complete"
        return (f"{self.destination}: {self.messages} messages on {self.channels} channels, "
                f"{self.metadata} metadata records, {self.attachments} attachments ({what})")


def recover_recording(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> RecoveryReport:
    """Write everything readable in `src` to `dst` as a complete MCAP file (same schemas, channels, metadata).

    Adds a "recovery" metadata record naming the source and what was salvaged.
    """
    src, dst = Path(src), Path(dst)
    scan = _scan(src, recover=True)
    try:
        if dst.resolve() == src.resolve():
            raise RecordingError(f"{dst}: the output must not be the input file")
    except OSError as exc:
        raise RecordingError(f"{dst}: {exc}") from None
    recording_note = None
    if not scan.complete or scan.notes:
        metadata_names = {record.name: dict(record.metadata) for record in scan.metadata}
        recording_note = _salvage_note(scan, metadata_names, 0, 0)
    try:
        with open(dst, "wb") as f:
            writer = McapWriter(f, compression=CompressionType.ZSTD)
            header = scan.header
            writer.start(profile=header.profile if header else "", library=header.library if header else "")
            for record in scan.metadata:
                writer.add_metadata(record.name, dict(record.metadata))
            writer.add_metadata("recovery", {"source": str(src), "salvage": recording_note or "complete",
                                             "messages": str(scan.message_count)})
            for record in scan.attachments:
                writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                      bytes(record.data))
            schema_ids: dict[int, int] = {}
            for schema_id, schema in scan.schemas.items():
                schema_ids[schema_id] = writer.register_schema(schema.name, schema.encoding, bytes(schema.data))
            channel_ids: dict[int, int] = {}
            for channel_id, channel in scan.channels.items():
                channel_ids[channel_id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0),
                    dict(channel.metadata))
            written = 0
            for message in scan.messages:
                new_id = channel_ids.get(message.channel_id)
                if new_id is None:
                    continue
                writer.add_message(new_id, message.log_time, bytes(message.data), message.publish_time,
                                   message.sequence)
                written += 1
            writer.finish()
    except (OSError, McapError) as exc:
        raise RecordingError(f"{dst}: cannot write the recovered recording: {exc}") from None
    return RecoveryReport(src, dst, written, len(channel_ids), len(scan.metadata) + 1, len(scan.attachments),
                          recording_note)


__all__ = ["ChannelInfo", "RecordedMessage", "Recording", "RecoveryReport", "read_recording", "recover_recording"]
