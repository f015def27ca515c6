"""What `hil replay --save` writes, read back from the .rrd with Rerun's own reader, against the recording.

The expectations come from `read_recording` (every message decoded by mcap's decoders), not from the
replay's bulk decoding: every entity, both timelines and every value of the time series, frames,
transforms and events must be what the MCAP file holds.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from benchmarks.replay import write_loop_session, write_synthetic_session
from recordings import JOINT_STATE, Recorder, read_recording
from recordings.columns import from_messages, from_raw
from recordings.raw import read_raw
from recordings.replay import as_session

_LEVELS = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "CRITICAL"}


def _env(tmp: Path) -> dict[str, str]:
    return {**os.environ, "XDG_CONFIG_HOME": str(tmp / "xdg"), "RERUN_ANALYTICS": "off"}


class Rrd:
    """An .rrd's temporal and static rows per entity, temporal rows in the order they were logged."""

    def __init__(self, path: Path) -> None:
        temporal: dict[str, list[pa.RecordBatch]] = {}
        self.static: dict[str, dict[str, Any]] = {}
        for chunk in RrdReader(path).stream():
            batch = chunk.to_record_batch()
            if chunk.is_static:
                row = {name: batch.column(name).to_pylist()[0] for name in batch.schema.names if ":" in name}
                self.static.setdefault(chunk.entity_path, {}).update(row)
            elif chunk.num_rows:
                temporal.setdefault(chunk.entity_path, []).append(batch)
        self.rows: dict[str, dict[str, list[Any]]] = {}
        for entity, batches in temporal.items():
            table = pa.Table.from_batches(batches, schema=pa.unify_schemas([b.schema for b in batches]))
            table = table.sort_by("rerun.controls.RowId")  # row ids increase in logging order
            self.rows[entity] = {name: table.column(name).to_pylist() for name in table.schema.names}

    def timelines(self, entity: str) -> tuple[list[int], list[int]]:
        rows = self.rows[entity]
        return rows["period"], [int(t.value) if hasattr(t, "value") else int(t.total_seconds() * 1e9)
                                for t in rows["sim_time"]]

    def column(self, entity: str, component: str) -> list[Any]:
        return [None if v is None else v for v in self.rows[entity][component]]


def _single(values: list[Any]) -> list[Any]:
    """A one-instance-per-row component as its instances."""
    assert all(v is not None and len(v) == 1 for v in values)
    return [v[0] for v in values]


def _replay_cli(mcap: Path, rrd: Path, tmp: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "hil", "replay", str(mcap), "--save", str(rrd)], capture_output=True,
                          text=True, timeout=120, env=_env(tmp), check=False)
    assert done.returncode == 0, done.stderr
    verify = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, timeout=60, env=_env(tmp), check=False)
    assert verify.returncode == 0, verify.stderr


@pytest.fixture(scope="module", params=["synthetic", "loop"])
def replayed(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Rrd]:
    """A session (every replay feature / the bench loop's channels and rates), replayed by `hil replay --save`."""
    tmp = tmp_path_factory.mktemp(request.param)
    mcap = tmp / "run.mcap"
    if request.param == "synthetic":
        write_synthetic_session(mcap, seconds=3.0)
    else:
        write_loop_session(mcap, seconds=2.0)
    _replay_cli(mcap, tmp / "run.rrd", tmp)
    return read_recording(mcap), Rrd(tmp / "run.rrd")


def _stamps(msgs: list[Any]) -> tuple[list[int], list[int]]:
    return [m.sequence for m in msgs], [m.log_time_ns for m in msgs]


def _joint_entities(recording: Any) -> Iterator[tuple[str, list[Any]]]:
    for topic, msgs in recording.messages.items():
        if recording.channels[topic].schema_name == JOINT_STATE:
            yield "/joints/" + topic.rsplit("/", 1)[-1], msgs


def test_every_topic_has_its_entities_and_nothing_else(replayed: tuple[Any, Rrd]) -> None:
    recording, rrd = replayed
    expected = {f"/cameras/{t.split('/')[2]}" for t in recording.messages if t.startswith("/camera/")}
    expected |= {entity for entity, _ in _joint_entities(recording)}
    expected |= {"/controller/" + t.rsplit("/", 1)[-1] for t in recording.messages if t.startswith("/controller/")}
    expected |= {f"/events/{m.message.name}" for m in recording.messages["/events"]}
    tf = recording.messages["/tf"][0].message.transforms
    parents = {t.child_frame_id: t.parent_frame_id for t in tf}

    def path(frame: str) -> str:
        if frame in parents:
            return f"{path(parents[frame])}/{frame}"
        return "/world" if frame == "world" else f"/world/{frame}"

    expected |= {path(t.child_frame_id) for t in tf}
    if "link5" in parents:
        expected |= {"/world/base/arm", "/cameras/overhead/detections/detections_overhead"}
    assert set(rrd.rows) == expected
    for entity in rrd.rows:
        assert set(rrd.rows[entity]) >= {"period", "sim_time"}, entity


def test_joint_series_hold_every_position_on_both_timelines(replayed: tuple[Any, Rrd]) -> None:
    recording, rrd = replayed
    names = list(dict.fromkeys(n for _, msgs in _joint_entities(recording) for m in msgs for n in m.message.name))
    for entity, msgs in _joint_entities(recording):
        assert rrd.timelines(entity) == _stamps(msgs)
        expected = [[dict(zip(m.message.name, m.message.position, strict=True)).get(n, math.nan) for n in names]
                    for m in msgs]
        np.testing.assert_array_equal(np.array(rrd.column(entity, "Scalars:scalars")), np.array(expected))
        kind = entity.rsplit("/", 1)[-1]
        assert rrd.static[entity]["SeriesLines:names"] == [f"{n} {kind}" for n in names]


def test_controller_series_hold_every_value(replayed: tuple[Any, Rrd]) -> None:
    recording, rrd = replayed
    for topic, msgs in recording.messages.items():
        if not topic.startswith("/controller/"):
            continue
        entity = "/controller/" + topic.rsplit("/", 1)[-1]
        assert rrd.timelines(entity) == _stamps(msgs)
        width = max(len(m.message.data) for m in msgs)
        expected = [list(m.message.data) + [math.nan] * (width - len(m.message.data)) for m in msgs]
        np.testing.assert_array_equal(np.array(rrd.column(entity, "Scalars:scalars")), np.array(expected))
        labels = msgs[0].message.layout.dim[0].label.split(",")
        assert rrd.static[entity]["SeriesLines:names"][:len(labels)] == labels


def test_camera_frames_are_the_recorded_jpeg_bytes(replayed: tuple[Any, Rrd]) -> None:
    recording, rrd = replayed
    for topic, msgs in recording.messages.items():
        if not topic.startswith("/camera/"):
            continue
        entity = f"/cameras/{topic.split('/')[2]}"
        assert rrd.timelines(entity) == _stamps(msgs)
        assert [bytes(b) for b in _single(rrd.column(entity, "EncodedImage:blob"))] == [m.message.data for m in msgs]
        assert set(_single(rrd.column(entity, "EncodedImage:media_type"))) == {"image/jpeg"}


def test_frames_events_and_the_arm_strip(replayed: tuple[Any, Rrd]) -> None:
    recording, rrd = replayed
    tf = recording.messages["/tf"]
    for child in [t.child_frame_id for t in tf[0].message.transforms]:
        entity = next(e for e in rrd.rows if e.endswith("/" + child) and e.startswith("/world"))
        rows = [(m, next(t for t in m.message.transforms if t.child_frame_id == child)) for m in tf]
        assert rrd.timelines(entity) == _stamps([m for m, _ in rows])
        translation = [[t.translation.x, t.translation.y, t.translation.z] for _, t in rows]
        rotation = [[t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w] for _, t in rows]
        np.testing.assert_array_equal(_single(rrd.column(entity, "Transform3D:translation")),
                                      np.float32(translation))
        np.testing.assert_array_equal(_single(rrd.column(entity, "Transform3D:quaternion")), np.float32(rotation))
    events = recording.messages["/events"]
    for source in {m.message.name for m in events}:
        mine = [m for m in events if m.message.name == source]
        assert rrd.timelines(f"/events/{source}") == _stamps(mine)
        assert _single(rrd.column(f"/events/{source}", "TextLog:text")) == [m.message.message for m in mine]
        assert _single(rrd.column(f"/events/{source}", "TextLog:level")) == [_LEVELS[m.message.level] for m in mine]
    if "/world/base/arm" in rrd.rows:  # each row: the link origins, composed from the latest pose of every link
        latest: dict[str, np.ndarray] = {}
        expected = []
        for m in tf:
            for t in m.message.transforms:
                x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
                pose = np.eye(4)
                pose[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
                pose[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
                latest[t.child_frame_id] = pose
            pose, points = np.eye(4), [np.zeros(3)]
            for frame in ("link1", "link2", "link3", "link4", "link5", "tool"):
                pose = pose @ latest[frame]
                points.append(pose[:3, 3].copy())
            expected.append(points)
        strips = _single(rrd.column("/world/base/arm", "LineStrips3D:strips"))
        np.testing.assert_allclose(np.array(strips), np.float32(expected), atol=1e-6)


def test_raw_and_decoded_reading_give_the_same_columns(tmp_path: Path) -> None:
    """The bulk decoding equals mcap's per-message decoding: names, labels, frames, every value, both timelines,
    with variable-length groups, joint names that change, effort and frame_id set, a big-endian message the bulk
    parser leaves to mcap's decoder; frames that come and go, appear twice in a message, sit at exact zeros
    (absent in protobuf), and a FrameTransforms with a field the bulk parser does not know."""
    path = tmp_path / "odd.mcap"
    with Recorder(path, run_info={}) as rec:
        for p in range(40):
            names = ["a", "b", "c"] if p < 20 else ["a", "é", "c", "dddd"]
            rec.joint_state("measured", p, p * 0.02, names, np.arange(len(names)) * 0.1 * p, np.ones(len(names)))
            rec.joint_state("target", p, p * 0.02, names, np.full(len(names), -0.5 * p))
            rec.internals("ibvs_singular_values", p, p * 0.02, None, np.linspace(1, 2, 1 + p % 5))
            rec.internals("image_error", p, p * 0.02, ["e_u", "e_v", "norm"], [p, -p, math.hypot(p, p)])
            tool = np.eye(4)
            tool[:3, 3] = (0.0, 0.01 * p, 0.3)
            frames = [("world", "base", np.eye(4)), ("base", "tool", tool)]
            if p % 4 == 1:
                frames.append(("base", "tool", tool @ tool))
            if p >= 10:
                frames.append(("tool", f"camera_{p % 3}", _rz(0.1 * p)))
            rec.transforms(p, p * 0.02, frames)
    _append_foreign_joint_states(path, tmp_path / "mixed.mcap")
    for mcap in (path, tmp_path / "mixed.mcap"):
        raw, undecodable = from_raw(read_raw(mcap))
        decoded = from_messages(as_session(read_recording(mcap)).topics)
        assert undecodable == 0 and raw.messages == decoded.messages and raw.duration_s == decoded.duration_s
        for kind in ("joints", "controller", "tf"):
            assert [t for t, _ in raw.kinds[kind]] == [t for t, _ in decoded.kinds[kind]]
            for (_, a), (_, b) in zip(raw.kinds[kind], decoded.kinds[kind], strict=True):
                assert a.stamps.period.tolist() == b.stamps.period.tolist()
                assert a.stamps.time_ns.tolist() == b.stamps.time_ns.tolist()
                if kind == "controller":
                    assert a.labels == b.labels
                    np.testing.assert_array_equal(a.values, b.values)
                elif kind == "joints":
                    assert a.names() == b.names()
                    assert _by_row(a) == _by_row(b)
                else:
                    assert list(a.frames) == list(b.frames)
                    for child, series in a.frames.items():
                        other = b.frames[child]
                        assert series.parent == other.parent and series.rows.tolist() == other.rows.tolist()
                        np.testing.assert_array_equal(series.translation, other.translation)
                        np.testing.assert_array_equal(series.rotation, other.rotation)


def _rz(angle: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    return pose


def _by_row(columns: Any) -> dict[int, tuple[tuple[str, ...], list[float]]]:
    return {int(r): (b.key, b.values[i].tolist()) for b in columns.blocks for i, r in enumerate(b.rows)}


def _big_endian_joint_state(sec: int, frame_id: str, names: list[str], position: list[float],
                            effort: list[float]) -> bytes:
    """A JointState in big-endian CDR (kind 0), which the recorder never writes."""
    out = bytearray(b"\x00\x00\x00\x00")

    def align(n: int) -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    def uint32(value: int) -> None:
        align(4)
        out.extend(struct.pack(">I", value))

    def string(text: str) -> None:
        uint32(len(text.encode()) + 1)
        out.extend(text.encode() + b"\x00")

    def float64s(values: list[float]) -> None:
        uint32(len(values))
        for value in values:
            align(8)
            out.extend(struct.pack(">d", value))

    uint32(sec)
    uint32(0)
    string(frame_id)
    uint32(len(names))
    for name in names:
        string(name)
    float64s(position)
    float64s([])
    float64s(effort)
    return bytes(out)


def _append_foreign_joint_states(src: Path, dst: Path) -> None:
    """`src`'s joint states and frames rewritten by mcap's own writer, plus a /joints/commanded channel with a
    frame id, effort, and every third message in big-endian CDR, and frames with an unknown field (42) added."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set
    from mcap_ros2._dynamic import serialize_dynamic

    from recordings.schemas import JOINT_STATE_MSGDEF

    encode = serialize_dynamic(JOINT_STATE, JOINT_STATE_MSGDEF)[JOINT_STATE]
    recording = read_recording(src)
    with open(dst, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema(JOINT_STATE, SchemaEncoding.ROS2, JOINT_STATE_MSGDEF.encode())
        ids = {topic: writer.register_channel(topic, MessageEncoding.CDR, schema)
               for topic in [*recording.messages, "/joints/commanded"] if topic.startswith("/joints/")}
        tf_schema = writer.register_schema("foxglove.FrameTransforms", SchemaEncoding.Protobuf,
                                           build_file_descriptor_set(FrameTransforms).SerializeToString())
        tf = writer.register_channel("/tf", MessageEncoding.Protobuf, tf_schema)
        for m in recording.messages["/tf"]:
            data = m.message.SerializeToString() + (b"\xd0\x02\x07" if m.sequence % 5 == 3 else b"")
            writer.add_message(tf, m.log_time_ns, data, m.log_time_ns, m.sequence)
        for topic, msgs in recording.messages.items():
            if topic in ids:
                for m in msgs:
                    message = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
                               "name": list(m.message.name), "position": list(m.message.position),
                               "velocity": list(m.message.velocity), "effort": []}
                    writer.add_message(ids[topic], m.log_time_ns, encode(message), m.log_time_ns, m.sequence)
        for p in range(9):
            names, position, effort = ["a", "z"], [0.25 * p, -1.0], [1.0, 2.0]
            data = _big_endian_joint_state(p, "base", names, position, effort) if p % 3 == 2 else encode(
                {"header": {"stamp": {"sec": p, "nanosec": 5}, "frame_id": "base"}, "name": names,
                 "position": position, "velocity": [], "effort": effort})
            writer.add_message(ids["/joints/commanded"], p * 20_000_000, data, p * 20_000_000, p)
        writer.finish()
