"""`Recorder`: one bench run to one MCAP file, encoded and written off the control thread.

The control thread only validates its arguments and hands them to the writer thread on a
bounded queue (`recordings.handoff`): joint and internals values as raw float64 bytes (a copy),
4x4 frames as copied arrays, camera images by reference (do not write into an image after
passing it). One writer thread encodes (JPEG/PNG, protobuf, CDR: `recordings.encoding`) and
writes. If the queue is full the message is dropped and counted per topic in `Recorder.lost`;
the losses are written into the summary metadata and as a final WARNING on /events. A caller with
no deadline to miss (a lockstep run: `full_wait_s`) waits for room instead, up to that long, so a
writer slowed by a loaded machine slows the run rather than losing what it records.

Crash safety: a chunk holds at most `chunk_seconds` of log time (and at most `chunk_bytes`),
and is written and flushed to the OS as it closes (fsync too with `fsync=True`), so a killed
process loses at most the chunk in progress and what was still queued. A chunk that gets no new
message for `chunk_seconds` of wall time (a stalled loop) is closed and flushed too. A recorder
still open at interpreter exit is closed then (summary "aborted": "interpreter exit").

File layout: header, metadata "run", attachments (bench.toml, scenario.toml, ...), chunks of
messages, then on close metadata "summary" and the MCAP summary section.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import json
import math
import operator
import os
import platform
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from types import TracebackType
from typing import Any, Final

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from recordings.encoding import MessageEncoder
from recordings.errors import RecordingError
from recordings.handoff import Handoff
from recordings.schemas import (
    EVENTS_TOPIC,
    LOG_LEVELS,
    TF_TOPIC,
    ChannelRegistry,
    camera_topic,
    controller_topic,
    joint_topic,
)

_IMAGE: Final = 1
_TF: Final = 2
_LOG: Final = 3
_JOINTS: Final = 4
_INTERNALS: Final = 5
_PAUSE: Final = 6
_CLOSE: Final = 7

#: the writer thread wakes this often to drain the queue (and sooner past the queue's high-water mark)
_POLL_S: Final = 0.01
#: the writer thread gives up the GIL after this much work for _YIELD_S, so a control thread
#: waiting for it is not held up for a whole switch interval (5 ms) by a backlog
_SLICE_S: Final = 0.0005
_YIELD_S: Final = 0.0001

CLOCKS = ("lockstep", "realtime")
LIBRARY = "visual-servo-hil recordings"
_UINT32: Final = 2**32  # MCAP sequence is a uint32
_UINT64: Final = 2**64  # MCAP log_time / publish_time are uint64 ns


def _dist_version(name: str = "visual-servo-hil") -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def _git_describe() -> str | None:
    """`git describe` of this checkout, once per process (it spawns git)."""
    try:
        done = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "describe", "--always", "--dirty",
                               "--tags"], capture_output=True, text=True, timeout=2.0, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    if done.returncode != 0:
        return None
    return done.stdout.strip() or None


def software_versions() -> dict[str, str]:
    """Versions written into the "run" metadata: python, numpy, opencv, mcap, this package, git."""
    versions = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "mcap": _dist_version("mcap"),
        "visual_servo_hil": _dist_version(),
    }
    git = _git_describe()
    if git:
        versions["git"] = git
    return versions


def _flatten(prefix: str, value: Any, out: dict[str, str]) -> None:
    """Mappings become dotted keys; lists (placements, faults) are JSON text, so tools can parse them."""
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), item, out)
    elif isinstance(value, (list, tuple)):
        out[prefix] = json.dumps(value, default=str)
    else:
        out[prefix] = str(value)


def _t_ns(t: float) -> int:
    if not (t >= 0.0 and math.isfinite(t)):
        raise ValueError(f"time {t!r} s is not a finite non-negative number of seconds")
    ns = round(t * 1e9)
    if ns >= _UINT64:
        raise ValueError(f"time {t!r} s is not a finite non-negative number of seconds")
    return ns


def _period(period: int) -> int:
    """The control period index as MCAP's uint32 sequence (checked here: a bad one would corrupt a chunk)."""
    try:
        value = operator.index(period)
    except TypeError:
        raise ValueError(f"period {period!r} is not an integer") from None
    if not 0 <= value < _UINT32:
        raise ValueError(f"period {value} is outside 0..{_UINT32 - 1} (MCAP sequence is a uint32)")
    return value


def _one_line(text: str) -> str:
    return " ".join(text.split())


#: recorders not yet closed, closed at interpreter exit (their writer threads are daemons)
_OPEN: weakref.WeakSet[Recorder] = weakref.WeakSet()


@atexit.register
def _close_open_recorders() -> None:
    for recorder in list(_OPEN):
        try:
            recorder.close({"aborted": "interpreter exit"})
        except RecordingError as exc:
            print(f"recorder: {exc}", file=sys.stderr)


def _float64_bytes(values: Sequence[float] | np.ndarray, n: int | None, what: str) -> bytes:
    """Little-endian float64 bytes of `values` (a copy), checked to hold `n` numbers (any count if None)."""
    try:
        array = np.asarray(values, dtype="<f8")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: not numbers ({exc})") from None
    if n is not None and array.size != n:
        raise ValueError(f"{what}: {array.size} values for {n} names")
    return array.tobytes()


def _str_tuple(names: Sequence[str], known: tuple[str, ...] | None) -> tuple[str, ...]:
    """`names` as a tuple of str; `known` itself when equal (the common case: the same names every period)."""
    names_t = names if type(names) is tuple else tuple(names)
    if names_t == known:
        return known
    return tuple(str(n) for n in names_t)


class Recorder:
    """Records one run to an MCAP file (see the module docstring); a context manager."""

    def __init__(self, path: str | os.PathLike[str], *, run_info: Mapping[str, Any],
                 attachments: Mapping[str, str] | None = None, chunk_seconds: float = 1.0,
                 queue_size: int = 4096, jpeg_quality: int = 90, image_format: str = "jpeg",
                 chunk_bytes: int = 8 * 2**20, fsync: bool = False, full_wait_s: float | None = None) -> None:
        if not chunk_seconds > 0.0:
            raise ValueError(f"chunk_seconds {chunk_seconds} must be positive")
        if queue_size < 1:
            raise ValueError(f"queue_size {queue_size} must be at least 1")
        if full_wait_s is not None and not full_wait_s >= 0.0:
            raise ValueError(f"full_wait_s {full_wait_s} must be at least 0 s (or None: drop at once)")
        self._full_wait_s = full_wait_s
        if not 0 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality {jpeg_quality} is not in [0, 100]")
        if image_format not in ("jpeg", "png"):
            raise ValueError(f"image_format {image_format!r}: choose jpeg or png")
        clock = run_info.get("clock")
        if clock is not None and clock not in CLOCKS:
            raise ValueError(f"run_info clock {clock!r}: choose from {', '.join(CLOCKS)}")
        self.path = Path(path)
        self.image_format = image_format
        self._chunk_ns = round(chunk_seconds * 1e9)
        self._chunk_seconds = float(chunk_seconds)
        self._fsync = fsync
        self._queue = Handoff(queue_size, _POLL_S)
        self._lost: dict[str, int] = {}
        self._lost_lock = threading.Lock()
        # control-thread caches: what a name resolves to, checked once
        self._topics: dict[tuple[int, str], str] = {}  # (kind, camera/role/topic) -> topic
        self._joint_names: dict[str, tuple[str, ...]] = {}  # topic -> its last names
        self._groups: dict[str, tuple[str, tuple[str, ...] | None, str | None]] = {}  # group -> topic, names, label
        self._closed = False
        self._close_lock = threading.Lock()
        self._summary: dict[str, str] | None = None
        # writer-thread state
        self._written: dict[str, int] = {}
        self._errors: list[str] = []
        self._fatal: str | None = None
        self._chunk_start: int | None = None
        self._first: tuple[int, int] | None = None  # (period, t_ns)
        self._last: tuple[int, int] = (0, 0)

        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed by the writer thread
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the recording: {exc.strerror or exc}") from exc
        self._writer = McapWriter(self._file, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"{LIBRARY} {_dist_version()}")
        self._encoder = MessageEncoder(ChannelRegistry(self._writer), image_format, jpeg_quality)
        run: dict[str, str] = {}
        _flatten("", dict(run_info), run)
        run.setdefault("start_time", datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z"))
        for name, version in software_versions().items():
            run.setdefault(f"version.{name}", version)
        run.setdefault("recorder.chunk_seconds", str(chunk_seconds))
        run.setdefault("recorder.image_format", image_format)
        self._writer.add_metadata("run", run)
        for name, text in (attachments or {}).items():
            media_type = "application/toml" if name.endswith(".toml") else "text/plain"
            self._writer.add_attachment(0, 0, name, media_type, text.encode())
        self._writer.flush()
        self._thread = threading.Thread(target=self._run, name=f"recorder {self.path.name}", daemon=True)
        self._thread.start()
        _OPEN.add(self)

    # ----------------------------------------------------------------- control thread

    @property
    def lost(self) -> dict[str, int]:
        """Messages dropped so far (queue full or not encodable), by topic."""
        with self._lost_lock:
            return dict(self._lost)

    @property
    def closed(self) -> bool:
        """True once `close` was called."""
        return self._closed

    def _put(self, item: tuple[Any, ...]) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: the recorder is closed")
        if not self._queue.offer(item) and (self._full_wait_s is None or not self._queue.offer_waiting(
                item, self._full_wait_s, self._writer_takes)):
            self._count_lost(item[1])

    def _writer_takes(self) -> bool:
        """Whether the writer thread still drains the queue (running, and not stopped by a fatal error)."""
        return self._thread.is_alive() and self._fatal is None

    def _count_lost(self, topic: str) -> None:
        with self._lost_lock:
            self._lost[topic] = self._lost.get(topic, 0) + 1

    def _topic(self, kind: int, name: str) -> str:
        """The topic of a camera, joint-state role or controller group (resolved and checked once per name)."""
        topic = self._topics.get((kind, name))
        if topic is None:
            resolve = {_IMAGE: camera_topic, _JOINTS: joint_topic, _INTERNALS: controller_topic}[kind]
            topic = self._topics[(kind, name)] = resolve(name)
        return topic

    def image(self, topic_or_camera: str, period: int, t: float, image_bgr: np.ndarray) -> None:
        """One camera frame (BGR or grey uint8), encoded in the writer thread (not copied: don't mutate it)."""
        topic = self._topic(_IMAGE, topic_or_camera)
        if not isinstance(image_bgr, np.ndarray) or image_bgr.dtype != np.uint8 or image_bgr.size == 0 or not (
                image_bgr.ndim == 2 or (image_bgr.ndim == 3 and image_bgr.shape[2] in (1, 3, 4))):
            raise ValueError(f"{topic}: an image must be a non-empty HxW or HxWxC (C = 1, 3, 4) uint8 array")
        self._put((_IMAGE, topic, _period(period), _t_ns(t), image_bgr))

    def transforms(self, period: int, t: float,
                   transforms: Sequence[tuple[str, str, np.ndarray]]) -> None:
        """Frame poses as (parent, child, 4x4 homogeneous transform of child in parent), metres."""
        copied = []
        for parent, child, matrix in transforms:
            m = np.array(matrix, dtype=np.float64)
            if m.shape != (4, 4):
                raise ValueError(f"transform {parent} -> {child}: shape {m.shape} is not 4x4")
            copied.append((str(parent), str(child), m))
        self._put((_TF, TF_TOPIC, _period(period), _t_ns(t), copied))

    def log(self, period: int, t: float, level: str, source: str, message: str) -> None:
        """An event on /events: level INFO, WARNING or ERROR (DEBUG, FATAL too), its source and text."""
        if level not in LOG_LEVELS:
            raise ValueError(f"log level {level!r}: choose from {', '.join(LOG_LEVELS)}")
        self._put((_LOG, EVENTS_TOPIC, _period(period), _t_ns(t), level, str(source), str(message)))

    def joint_state(self, topic: str, period: int, t: float, names: Sequence[str],
                    positions: Sequence[float] | np.ndarray,
                    velocities: Sequence[float] | np.ndarray | None = None) -> None:
        """A joint state ("commanded", "measured", "target" or its /joints/ topic): rad and rad/s."""
        full = self._topic(_JOINTS, topic)
        names_t = _str_tuple(names, self._joint_names.get(full))
        self._joint_names[full] = names_t
        n = len(names_t)
        q = _float64_bytes(positions, n, f"{full} positions")
        dq = b"" if velocities is None else _float64_bytes(velocities, n, f"{full} velocities")
        self._put((_JOINTS, full, _period(period), _t_ns(t), names_t, q, dq))

    def internals(self, group: str, period: int, t: float, names: Sequence[str] | None,
                  values: Sequence[float] | np.ndarray) -> None:
        """Controller internals on /controller/<group>; names are fixed at the group's first use.

        `names=None` makes a variable-length group (e.g. ibvs_singular_values), its elements
        labelled "0", "1", ... per message.
        """
        known = self._groups.get(group)
        if known is None:
            topic = controller_topic(group)
            names_t = None if names is None else _str_tuple(names, None)
            known = self._groups[group] = (topic, names_t, None if names_t is None else ",".join(names_t))
        topic, names_t, label = known
        if names is None or names_t is None:
            if names is not names_t:
                raise ValueError(f"{topic}: names {names if names is None else tuple(names)} differ from the "
                                 f"group's names {names_t}")
            data = _float64_bytes(values, None, topic)
        else:
            given = _str_tuple(names, names_t)
            if given is not names_t and given != names_t:
                raise ValueError(f"{topic}: names {tuple(names)} differ from the group's names {names_t}")
            data = _float64_bytes(values, len(names_t), topic)
        self._put((_INTERNALS, topic, _period(period), _t_ns(t), label, data))

    def close(self, summary: Mapping[str, Any] | None = None) -> dict[str, str]:
        """Flush, write the summary metadata and finish the file; returns the summary.

        Idempotent and safe from any thread: a second call waits for the first and returns the
        same summary (or raises the same RecordingError if writing failed).
        """
        with self._close_lock:
            if not self._closed:
                self._closed = True
                _OPEN.discard(self)
                self._queue.force((_CLOSE, "", dict(summary or {})))
                self._thread.join()
                if self._fatal is None and self._summary is None:
                    self._fatal = "the writer thread stopped before finishing the file"
        if self._fatal is not None:
            raise RecordingError(f"{self.path}: {self._fatal}")
        return dict(self._summary or {})

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is None:
            self.close()
            return
        # The exception in flight (a device fault, say) is the news: a recording that could not
        # be finished is added to it as a note instead of replacing it.
        try:
            self.close({"aborted": f"{exc_type.__name__ if exc_type else 'error'}: {_one_line(str(exc))}"})
        except RecordingError as failed:
            exc.add_note(f"and the recording failed: {failed}")

    def _pause_writer(self) -> threading.Event:
        """Test hook: park the writer thread with the queue drained; set the returned event to resume."""
        reached, resume = threading.Event(), threading.Event()
        self._queue.force((_PAUSE, "", reached, resume))
        if not reached.wait(10.0):
            raise RecordingError(f"{self.path}: the writer thread did not pause")
        return resume

    # ------------------------------------------------------------------ writer thread

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # a bug here must not leave close() waiting or the file open
            self._fatal = self._fatal or f"the writer thread failed: {type(exc).__name__}: {_one_line(str(exc))}"
            with contextlib.suppress(OSError):
                self._file.close()
            raise

    def _loop(self) -> None:
        handoff = self._queue
        last_item = time.monotonic()
        slice_end = 0.0
        while True:
            item = handoff.take()
            if item is None:
                if self._chunk_start is not None and time.monotonic() - last_item >= self._chunk_seconds:
                    self._flush_stalled()  # the loop stalled: put the open chunk on disk now
                handoff.wait()
                slice_end = time.perf_counter() + _SLICE_S
                continue
            kind = item[0]
            if kind == _CLOSE:
                self._finish(item[2])
                return
            if kind == _PAUSE:
                item[2].set()
                item[3].wait()
                continue
            last_item = time.monotonic()
            if self._fatal is not None:
                self._count_lost(item[1])
                continue
            try:
                self._write(item)
            except OSError as exc:
                self._fatal = f"writing failed: {exc.strerror or exc}"
                self._count_lost(item[1])
            except Exception as exc:
                self._errors.append(f"{item[1]}: {type(exc).__name__}: {_one_line(str(exc))}")
                self._count_lost(item[1])
            if time.perf_counter() >= slice_end:  # a backlog: let a waiting control thread have the GIL
                time.sleep(_YIELD_S)
                slice_end = time.perf_counter() + _SLICE_S

    def _flush_stalled(self) -> None:
        if self._fatal is None:
            try:
                self._flush_chunk()
            except OSError as exc:
                self._fatal = f"writing failed: {exc.strerror or exc}"
        self._chunk_start = None

    def _write(self, item: tuple[Any, ...]) -> None:
        kind, topic, period, t_ns = item[:4]
        encoder = self._encoder
        if kind == _JOINTS:
            channel_id, data = encoder.joint_state(topic, t_ns, item[4], item[5], item[6])
        elif kind == _INTERNALS:
            channel_id, data = encoder.internals(topic, item[4], item[5])
        elif kind == _TF:
            channel_id, data = encoder.transforms(t_ns, item[4])
        elif kind == _IMAGE:
            channel_id, data = encoder.image(topic, t_ns, item[4])
        else:
            channel_id, data = encoder.log(t_ns, item[4], item[5], item[6])
        self._add(channel_id, topic, period, t_ns, data)

    def _add(self, channel_id: int, topic: str, period: int, t_ns: int, data: bytes) -> None:
        if self._chunk_start is not None and abs(t_ns - self._chunk_start) >= self._chunk_ns:
            self._flush_chunk()
        if self._chunk_start is None:
            self._chunk_start = t_ns
        self._writer.add_message(channel_id=channel_id, log_time=t_ns, data=data, publish_time=t_ns,
                                 sequence=period)
        self._written[topic] = self._written.get(topic, 0) + 1
        if self._first is None:
            self._first = (period, t_ns)
        self._last = (max(self._last[0], period), max(self._last[1], t_ns))

    def _flush_chunk(self) -> None:
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._chunk_start = None

    def _finish(self, caller_summary: dict[str, Any]) -> None:
        try:
            if self._fatal is None:
                lost = self.lost
                total_lost = sum(lost.values())
                if total_lost:
                    detail = ", ".join(f"{topic} {n}" for topic, n in sorted(lost.items()))
                    text = f"recorder lost {total_lost} messages (queue full or not encodable): {detail}"
                    if self._errors:
                        text += f"; first error: {self._errors[0]}"
                    self._write((_LOG, EVENTS_TOPIC, self._last[0], self._last[1], "WARNING", "recorder", text))
                summary = self._summary_record(caller_summary, lost)
                self._writer.flush()
                self._writer.add_metadata("summary", summary)
                self._writer.finish()
                self._summary = summary
        except OSError as exc:
            self._fatal = f"finishing failed: {exc.strerror or exc}"
        except Exception as exc:
            self._fatal = f"finishing failed: {type(exc).__name__}: {_one_line(str(exc))}"
        finally:
            try:
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
            except OSError as exc:
                self._fatal = self._fatal or f"finishing failed: {exc.strerror or exc}"
            self._file.close()

    def _summary_record(self, caller: dict[str, Any], lost: dict[str, int]) -> dict[str, str]:
        first_period, first_t = self._first if self._first is not None else (0, 0)
        periods = self._last[0] - first_period + 1 if self._first is not None else 0
        record = {
            "periods": str(periods),
            "duration_s": f"{(self._last[1] - first_t) / 1e9:.9g}",
            "messages_total": str(sum(self._written.values())),
            "lost_total": str(sum(lost.values())),
        }
        for topic, n in sorted(self._written.items()):
            record[f"messages.{topic}"] = str(n)
        for topic, n in sorted(lost.items()):
            record[f"lost.{topic}"] = str(n)
        if self._errors:
            record["errors"] = str(len(self._errors))
            record["first_error"] = self._errors[0]
        flat: dict[str, str] = {}
        _flatten("", caller, flat)
        for key, value in flat.items():
            record[f"result.{key}" if key in record else key] = value
        return record


__all__ = ["CLOCKS", "Recorder", "software_versions"]
