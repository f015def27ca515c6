"""Fuzz target: the recording reader and its salvage (recordings/reader.py) on damaged copies of a real file.

The sample (recording_sample.py) is recorded once; each input is a copy of it truncated (often at a
record boundary), with bits flipped, bytes inserted, deleted, duplicated or overwritten, a record's
length field lied about, or spliced with itself, written over one file in a memory-backed directory
(the reader takes paths). Each input is read as a complete file; if that raises RecordingError (the
documented error), it is salvaged (`recover=True`), and every 16th salvage is also rewritten with
`recover_recording` and the result read back. Oracle: a file read as complete (no salvage note)
holds exactly the sample's messages, channels and attachments (its metadata and header strings are
not covered by any CRC of the format, so they may differ); a salvage holds only messages and
attachments of the sample; a rewritten salvage reads back complete with the same messages.
"""

from __future__ import annotations

import random
import struct
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.recording_sample import sample_recording
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from recordings import Recording, RecordingError, read_recording, recover_recording

_MAGIC = 8
_REWRITE_EVERY = 16


def record_offsets(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every top-level record of an MCAP file (opcode, u64 length, content)."""
    out, i = [], _MAGIC
    while i + 9 <= len(data) - _MAGIC:
        (length,) = struct.unpack_from("<Q", data, i + 1)
        out.append((i, length))
        i += 9 + length
    return out


def _messages(rec: Recording) -> set[tuple[Any, ...]]:
    return {(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, repr(m.message))
            for msgs in rec.messages.values() for m in msgs}


def _channels(rec: Recording) -> dict[str, Any]:
    return {topic: (c.schema_name, c.schema_encoding, c.message_encoding, c.count, c.first_time_ns, c.last_time_ns)
            for topic, c in rec.channels.items()}


def _damage(rng: random.Random, mutator: Mutator, data: bytes, records: list[tuple[int, int]]) -> tuple[str, bytes]:
    """(what was done, the damaged bytes)."""
    roll = rng.random()
    if roll < 0.2:  # truncated at a record boundary (a killed writer) or anywhere
        return "truncated", data[:rng.choice(records)[0]] if rng.random() < 0.5 else mutator.truncate(data)
    if roll < 0.5:
        return "bits flipped", mutator.flip(data)
    if roll < 0.65:  # a record's length field lies
        offset, length = rng.choice(records)
        lie = rng.choice((0, 1, length - 1, length + 1, length * 2, 2**31, 2**40, 2**63, 2**64 - 1))
        return f"length of the record at {offset} {length} -> {lie}", \
            data[:offset + 1] + struct.pack("<Q", max(0, lie)) + data[offset + 9:]
    if roll < 0.75:  # a record dropped, or repeated
        offset, length = rng.choice(records)
        record = data[offset:offset + 9 + length]
        twice = rng.random() < 0.5
        return f"record at {offset} {'repeated' if twice else 'dropped'}", \
            data[:offset] + (record + record if twice else b"") + data[offset + 9 + length:]
    return "bytes mutated", mutator.mutate(data, [data])


def _describe(what: str, data: bytes, original: bytes) -> str:
    first = next((i for i, (a, b) in enumerate(zip(data, original, strict=False)) if a != b), min(len(data),
                                                                                                  len(original)))
    return f"{what}: {len(data)} bytes, the first change at byte {first}"


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` damaged copies of the sample through the reader and the salvage; see the module docstring."""
    rng = random.Random(seed)
    mutator = Mutator(rng)
    tally = Tally("mcap_reader", watchdog)
    shm = Path("/dev/shm")
    with tempfile.TemporaryDirectory(prefix="fuzz-mcap-", dir=shm if shm.is_dir() else None) as tmp:
        sample = sample_recording(Path(tmp) / "sample.mcap")
        original = sample.read_bytes()
        truth = read_recording(sample)
        messages, channels, attachments = _messages(truth), _channels(truth), truth.attachments
        records = record_offsets(original)
        path, rewritten = Path(tmp) / "input.mcap", Path(tmp) / "recovered.mcap"
        salvages = [0]
        for _ in range(count):
            what, data = _damage(rng, mutator, original, records)

            def read(data: bytes = data) -> bool:
                path.write_bytes(data)
                try:
                    rec = read_recording(path)
                except RecordingError:
                    pass
                else:
                    if rec.salvage is not None:
                        raise GarbageAccepted(f"a complete read with a salvage note: {rec.salvage}")
                    if _messages(rec) != messages or _channels(rec) != channels or rec.attachments != attachments:
                        raise GarbageAccepted("a damaged file read as complete with other content")
                    return True
                rec = read_recording(path, recover=True)
                if not _messages(rec) <= messages or any(attachments.get(k) != v for k, v in rec.attachments.items()):
                    raise GarbageAccepted(f"a salvage holds what the sample did not ({rec.salvage})")
                salvages[0] += 1
                if salvages[0] % _REWRITE_EVERY == 0:
                    recover_recording(path, rewritten)
                    again = read_recording(rewritten)
                    if again.salvage is not None or _messages(again) != _messages(rec):
                        raise GarbageAccepted(f"a rewritten salvage reads back otherwise ({again.salvage})")
                return False

            tally.feed(read, (RecordingError,), _describe(what, data, original))
    return tally
