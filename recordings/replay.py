"""Replay a recorded session in Rerun: cameras, the arm in 3-D, controller time series, events.

`replay_to_rerun(recording, save=..., spawn=...)` logs a recording (as read by
`recordings.reader.read_recording`) on two timelines, `period` (the control period index, MCAP
`sequence`) and `sim_time` (the run clock, MCAP log_time), and sends a curated blueprint with it.
Time series go in columns (`send_columns`), never row by row. Camera frames stay encoded.

Entity paths:
    cameras/<camera>                     EncodedImage (JPEG/PNG as recorded)
    cameras/<camera>/detections/<group>  Boxes2D or Points2D from a /controller/detections* group
    world/<frame>/<frame>/...            Transform3D per /tf frame (base/link1/.../tool/gripper_camera)
    world/<arm root>/arm                 LineStrips3D through the arm's link origins
    world/table, world/objects, world/targets   Boxes3D / Points3D (table default or run metadata)
    joints/<commanded|measured|target>   Scalars, one series per joint (same colour per joint)
    controller/<group>                   Scalars, one series per layout label
    events/<source>                      TextLog with levels
"""

from __future__ import annotations

import ast
import json
import os
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from recordings.errors import RecordingError
from recordings.reader import Recording, read_recording

#: foxglove.Log level -> Rerun TextLogLevel
_LOG_LEVELS = {0: "UNKNOWN", 1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "CRITICAL"}

#: one colour per joint, shared by its commanded, measured and target series
_JOINT_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                  (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
_SERIES_WIDTH = {"measured": 2.5, "commanded": 1.0, "target": 1.0}

#: default work-cell table (sim_backends.workcell.layout.Table): centre, size [m]; z = 0 is its top
_TABLE_CENTRE, _TABLE_SIZE, _TABLE_THICKNESS = (0.25, 0.0), (0.8, 1.0), 0.02


class ViewerUnavailable(RecordingError):
    """The Rerun viewer cannot be started here (no display, no executable): save an .rrd instead."""


@dataclass(frozen=True)
class Message:
    """One decoded message: run clock [ns], control period index, decoded payload."""

    log_time: int
    sequence: int
    data: Any


@dataclass
class Session:
    """What replay needs of a recording: decoded messages per topic, metadata, attachments, salvage."""

    topics: dict[str, list[Message]]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    salvage: str | None = None
    path: Path | None = None


@dataclass(frozen=True)
class ReplayStats:
    """What a replay logged."""

    messages: int
    duration_s: float
    entities: tuple[str, ...]
    salvage: str | None = None


# --------------------------------------------------------------------------------------------
# Reading


def load_recording(path: str | os.PathLike[str], *, recover: bool = False) -> Recording:
    """Read a recording for replay (`recordings.reader.read_recording`; RecordingError in one line)."""
    return read_recording(path, recover=recover)


def as_session(recording: Recording | Session) -> Session:
    """What replay needs of a Recording: messages per topic in log-time order, metadata, salvage."""
    if isinstance(recording, Session):
        return recording
    # read_recording already orders each topic by (log time, sequence)
    topics = {topic: [Message(m.log_time_ns, m.sequence, m.message) for m in msgs]
              for topic, msgs in recording.messages.items()}
    return Session(topics, dict(recording.metadata), dict(recording.attachments), recording.salvage, recording.path)


# --------------------------------------------------------------------------------------------
# Logging


def _times(msgs: Sequence[Message]) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("period", sequence=np.fromiter((m.sequence for m in msgs), np.int64, len(msgs))),
        rr.TimeColumn("sim_time", duration=np.fromiter((m.log_time for m in msgs), np.int64, len(msgs))
                      .astype("timedelta64[ns]")),
    ]


def _type_name(data: Any) -> str:
    descriptor = getattr(data, "DESCRIPTOR", None)
    return descriptor.full_name if descriptor is not None else type(data).__name__


def _media_type(fmt: str) -> str:
    fmt = fmt.lower().strip()
    if "/" in fmt:
        return fmt
    return {"jpg": "image/jpeg", "jpeg": "image/jpeg", "png": "image/png"}.get(fmt, f"image/{fmt}")


def _camera_name(topic: str) -> str:
    parts = [p for p in topic.split("/") if p and p not in ("camera", "cameras", "image", "compressed")]
    return parts[0] if parts else "camera"


#: camera frames per send_columns call: a long run becomes many moderate chunks, not one huge one
_IMAGE_BATCH = 32


def _log_images(rec: rr.RecordingStream, entity: str, msgs: Sequence[Message]) -> None:
    for start in range(0, len(msgs), _IMAGE_BATCH):
        batch = msgs[start:start + _IMAGE_BATCH]
        rec.send_columns(entity, indexes=_times(batch), columns=rr.EncodedImage.columns(
            blob=[bytes(m.data.data) for m in batch], media_type=[_media_type(m.data.format) for m in batch]))


def _padded(rows: Sequence[Sequence[float]], width: int) -> np.ndarray:
    out = np.full((len(rows), width), np.nan)
    for i, row in enumerate(rows):
        n = min(len(row), width)
        out[i, :n] = row[:n]
    return out


def _log_joints(rec: rr.RecordingStream, kind: str, msgs: Sequence[Message], joint_order: list[str]) -> None:
    index = {name: i for i, name in enumerate(joint_order)}
    values = np.full((len(msgs), len(joint_order)), np.nan)
    for r, m in enumerate(msgs):
        for name, q in zip(m.data.name, m.data.position, strict=False):
            values[r, index[name]] = q
    entity = f"joints/{kind}"
    width = _SERIES_WIDTH.get(kind, 1.5)
    rec.log(entity, rr.SeriesLines(colors=[_JOINT_COLOURS[i % len(_JOINT_COLOURS)] for i in range(len(joint_order))],
                                   names=[f"{name} {kind}" for name in joint_order],
                                   widths=[width] * len(joint_order)), static=True)
    rec.send_columns(entity, indexes=_times(msgs), columns=rr.Scalars.columns(scalars=values))


def _labels(data: Any) -> list[str]:
    dims = list(getattr(getattr(data, "layout", None), "dim", []) or [])
    label = dims[0].label if dims else ""
    return [s.strip() for s in label.split(",") if s.strip()]


def _log_controller(rec: rr.RecordingStream, group: str, msgs: Sequence[Message]) -> None:
    rows = [list(m.data.data) for m in msgs]
    labels = _labels(msgs[0].data)
    width = max(len(labels), *(len(r) for r in rows))
    names = labels + [f"{group}[{i}]" for i in range(len(labels), width)]
    entity = f"controller/{group}"
    rec.log(entity, rr.SeriesLines(names=names[:width]), static=True)
    rec.send_columns(entity, indexes=_times(msgs), columns=rr.Scalars.columns(scalars=_padded(rows, width)))


_DET_LABEL = re.compile(r"^(u|v|w|h|x|y|width|height)(?:_?(\d+))?$")


def _log_detections(rec: rr.RecordingStream, entity: str, msgs: Sequence[Message]) -> bool:
    """Draw a detections group over its camera: u,v[,w,h] per detection (suffixes 0, 1, ...)."""
    fields: dict[str, dict[str, int]] = {}
    for col, label in enumerate(_labels(msgs[0].data)):
        match = _DET_LABEL.match(label)
        if match:
            key = {"x": "u", "y": "v", "width": "w", "height": "h"}.get(match[1], match[1])
            fields.setdefault(match[2] or "", {})[key] = col
    dets = [d for d in fields.values() if "u" in d and "v" in d]
    if not dets:
        return False
    boxes = all("w" in d and "h" in d for d in dets)
    centres, sizes, lengths = [], [], []
    for m in msgs:
        row, n = list(m.data.data), 0
        for d in dets:
            vals = [row[d[k]] if d[k] < len(row) else float("nan") for k in ("u", "v", "w", "h") if k in d]
            if not all(np.isfinite(vals)):
                continue
            centres.append(vals[:2])
            if boxes:
                sizes.append(vals[2:4])
            n += 1
        lengths.append(n)
    if boxes:
        columns = rr.Boxes2D.columns(centers=np.reshape(centres, (-1, 2)), half_sizes=np.reshape(sizes, (-1, 2)) / 2)
    else:
        columns = rr.Points2D.columns(positions=np.reshape(centres, (-1, 2)))
    rec.log(entity, rr.Boxes2D.from_fields(colors=[(0, 255, 0)]) if boxes else rr.Points2D.from_fields(
        colors=[(0, 255, 0)], radii=[4.0]), static=True)
    rec.send_columns(entity, indexes=_times(msgs), columns=columns.partition(lengths))
    return True


def _log_events(rec: rr.RecordingStream, msgs: Sequence[Message]) -> list[str]:
    by_source: dict[str, list[Message]] = {}
    for m in msgs:
        by_source.setdefault(m.data.name or "unknown", []).append(m)
    entities = []
    for source, group in by_source.items():
        entity = f"events/{_safe(source)}"
        rec.send_columns(entity, indexes=_times(group), columns=rr.TextLog.columns(
            text=[m.data.message for m in group], level=[_LOG_LEVELS.get(int(m.data.level), "INFO") for m in group]))
        entities.append(entity)
    return entities


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name) or "_"


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q / (np.linalg.norm(q) or 1.0)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _log_tf(rec: rr.RecordingStream, msgs: Sequence[Message]) -> list[str]:
    """Log /tf as a Transform3D entity hierarchy under world/, and a line strip through the arm."""
    parent: dict[str, str] = {}
    rows: dict[str, list[tuple[Message, np.ndarray, np.ndarray]]] = {}
    for m in msgs:
        for tr in m.data.transforms:
            parent[tr.child_frame_id] = tr.parent_frame_id
            t = np.array([tr.translation.x, tr.translation.y, tr.translation.z])
            q = np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w])
            rows.setdefault(tr.child_frame_id, []).append((m, t, q))

    paths: dict[str, str] = {}

    def path_of(frame: str, depth: int = 0) -> str:
        if frame not in paths:
            up = parent.get(frame)
            if up is None or depth > 64:
                paths[frame] = "world" if frame == "world" else f"world/{_safe(frame)}"
            else:
                paths[frame] = f"{path_of(up, depth + 1)}/{_safe(frame)}"
        return paths[frame]

    entities = []
    for frame, frame_rows in rows.items():
        entity = path_of(frame)
        rec.log(entity, rr.TransformAxes3D(axis_length=0.04), static=True)
        rec.send_columns(entity, indexes=_times([r[0] for r in frame_rows]), columns=rr.Transform3D.columns(
            translation=np.array([r[1] for r in frame_rows]), quaternion=np.array([r[2] for r in frame_rows])))
        entities.append(entity)

    # The arm: the longest chain from a root, camera frames left out.
    def chain(frame: str) -> list[str]:
        out = [frame]
        while out[-1] in parent and len(out) < 64:
            out.append(parent[out[-1]])
        return out[::-1]

    arm_frames = [f for f in rows if "camera" not in f]
    if not arm_frames:
        return entities
    links = max((chain(f) for f in arm_frames), key=len)
    if len(links) < 3:
        return entities
    latest: dict[str, np.ndarray] = {}
    strips = []
    for m in msgs:
        for tr in m.data.transforms:
            pose = np.eye(4)
            pose[:3, :3] = _quat_matrix(np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]))
            pose[:3, 3] = (tr.translation.x, tr.translation.y, tr.translation.z)
            latest[tr.child_frame_id] = pose
        pose, points = np.eye(4), [np.zeros(3)]
        for frame in links[1:]:
            pose = pose @ latest.get(frame, np.eye(4))
            points.append(pose[:3, 3].copy())
        strips.append(np.array(points))
    entity = f"{path_of(links[0])}/arm"
    rec.log(entity, rr.LineStrips3D.from_fields(colors=[(230, 230, 230)], radii=[0.008]), static=True)
    rec.send_columns(entity, indexes=_times(msgs), columns=rr.LineStrips3D.columns(strips=strips))
    entities.append(entity)
    return entities


def _literal(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return None


def _run_value(session: Session, *keys: str) -> Any:
    """A value of the run metadata (flattened keys: "table.centre" also matches "scenario.table.centre")."""
    run = session.metadata.get("run", {})
    for key in keys:
        for name, text in run.items():
            if name == key or name.endswith("." + key):
                value = _literal(text)
                if value is not None:
                    return value
    return None


def _pair(value: Any, default: tuple[float, float]) -> tuple[float, float]:
    if isinstance(value, list | tuple) and len(value) >= 2 and all(isinstance(v, int | float) for v in value[:2]):
        return float(value[0]), float(value[1])
    return default


def _log_scene(rec: rr.RecordingStream, session: Session) -> list[str]:
    """The table (run metadata table.centre/size, else the default work cell) and any objects/targets."""
    cx, cy = _pair(_run_value(session, "table.centre", "table.center"), _TABLE_CENTRE)
    sx, sy = _pair(_run_value(session, "table.size"), _TABLE_SIZE)
    rec.log("world/table", rr.Boxes3D(centers=[(cx, cy, -_TABLE_THICKNESS / 2)], sizes=[(sx, sy, _TABLE_THICKNESS)],
                                      colors=[(170, 190, 205)], fill_mode="solid"), static=True)
    entities = ["world/table"]
    for key in ("objects", "targets"):
        items = _run_value(session, key)
        if not isinstance(items, list):
            continue
        positions, labels = [], []
        for item in items:
            if isinstance(item, dict):
                xyz = item.get("position") or item.get("centre") or item.get("xyz")
                name = str(item.get("name") or item.get("shape") or key[:-1])
            else:
                xyz, name = item, key[:-1]
            if isinstance(xyz, list | tuple) and len(xyz) >= 2 and all(isinstance(v, int | float) for v in xyz[:3]):
                positions.append([*map(float, xyz[:3]), 0.0][:3])
                labels.append(name)
        if positions:
            colour = (230, 80, 60) if key == "objects" else (60, 200, 90)
            rec.log(f"world/{key}", rr.Points3D(positions, labels=labels, colors=[colour], radii=[0.012]), static=True)
            entities.append(f"world/{key}")
    return entities


def _classify(session: Session) -> dict[str, list[tuple[str, list[Message]]]]:
    kinds: dict[str, list[tuple[str, list[Message]]]] = {k: [] for k in
                                                          ("image", "joints", "controller", "tf", "log", "other")}
    for topic, msgs in sorted(session.topics.items()):
        if not msgs:
            continue
        name = _type_name(msgs[0].data)
        data = msgs[0].data
        if name == "foxglove.CompressedImage":
            kinds["image"].append((topic, msgs))
        elif name == "foxglove.FrameTransforms":
            kinds["tf"].append((topic, msgs))
        elif name == "foxglove.Log":
            kinds["log"].append((topic, msgs))
        elif hasattr(data, "position") and hasattr(data, "name"):
            kinds["joints"].append((topic, msgs))
        elif hasattr(data, "layout") and hasattr(data, "data"):
            kinds["controller"].append((topic, msgs))
        else:
            kinds["other"].append((topic, msgs))
    return kinds


def _view_name(group: str) -> str:
    return group.replace("_", " ")


def build_blueprint(entities: Iterable[str]) -> rrb.Blueprint:
    """The curated layout: cameras side by side with the 3-D arm; time series and the event log below."""
    entities = list(entities)
    cameras = sorted({e.split("/")[1] for e in entities if e.startswith("cameras/")},
                     key=lambda c: (c != "overhead", c != "gripper", c))
    top: list[rrb.View] = [rrb.Spatial2DView(name=f"{c} camera", origin=f"cameras/{c}") for c in cameras]
    top.append(rrb.Spatial3DView(name="arm", origin="world"))
    groups = sorted({e.split("/")[1] for e in entities if e.startswith("controller/")})
    plots: list[rrb.View] = []
    for group in ("image_error", "reactive_velocity"):
        if group in groups:
            plots.append(rrb.TimeSeriesView(name=_view_name(group), origin=f"controller/{group}"))
    joint_kinds = {e.split("/")[1] for e in entities if e.startswith("joints/")}
    tabs: list[rrb.View] = []
    if joint_kinds:
        shown = [f"joints/{k}" for k in ("commanded", "measured") if k in joint_kinds] or ["joints/**"]
        tabs.append(rrb.TimeSeriesView(name="joints: commanded vs measured", origin="joints", contents=shown))
        if "target" in joint_kinds:
            tabs.append(rrb.TimeSeriesView(name="joints: target vs measured", origin="joints",
                                           contents=["joints/target", "joints/measured"]))
    tabs += [rrb.TimeSeriesView(name=_view_name(g), origin=f"controller/{g}") for g in groups
             if g not in ("image_error", "reactive_velocity")]
    bottom: list[Any] = []
    if plots:
        bottom.append(rrb.Vertical(*plots))
    if tabs:
        bottom.append(rrb.Tabs(*tabs))
    bottom.append(rrb.TextLogView(name="events", origin="events"))
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(*top), rrb.Horizontal(*bottom, column_shares=[2] * (len(bottom) - 1) + [1.5]),
                     row_shares=[3, 2]),
        rrb.TimePanel(timeline="sim_time"),
    )


def _check_viewer_possible() -> None:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerUnavailable("no display for the Rerun viewer (DISPLAY/WAYLAND_DISPLAY unset); "
                          "use --save RUN.rrd and open it where a viewer runs")


def _log_session(rec: rr.RecordingStream, session: Session) -> list[str]:
    kinds = _classify(session)
    entities: list[str] = []
    cameras = set()
    for topic, msgs in kinds["image"]:
        camera = _safe(_camera_name(topic))
        cameras.add(camera)
        _log_images(rec, f"cameras/{camera}", msgs)
        entities.append(f"cameras/{camera}")
    joints_topics = kinds["joints"]
    order: list[str] = []
    for _topic, msgs in joints_topics:
        for m in msgs:
            order += [n for n in m.data.name if n not in order]
    for topic, msgs in joints_topics:
        kind = _safe(topic.strip("/").split("/")[-1])
        _log_joints(rec, kind, msgs, order)
        entities.append(f"joints/{kind}")
    for topic, msgs in kinds["controller"]:
        group = _safe(topic.strip("/").split("/")[-1])
        _log_controller(rec, group, msgs)
        entities.append(f"controller/{group}")
        if group.startswith("detection"):
            camera = "gripper" if "gripper" in group else "overhead"
            if camera in cameras and _log_detections(rec, f"cameras/{camera}/detections/{group}", msgs):
                entities.append(f"cameras/{camera}/detections/{group}")
    for _topic, msgs in kinds["tf"]:
        entities += _log_tf(rec, msgs)
    entities += _log_scene(rec, session)
    for _topic, msgs in kinds["log"]:
        entities += _log_events(rec, msgs)
    return entities


def replay_to_rerun(recording: Recording | Session, *, save: Path | None = None, spawn: bool = False,
                    application_id: str = "visual-servo-hil") -> ReplayStats:
    """Log a recording to Rerun with the curated blueprint: into a .rrd (`save`) and/or a spawned viewer."""
    if save is None and not spawn:
        raise ValueError("replay_to_rerun needs save=PATH or spawn=True")
    session = as_session(recording)
    entities_planned = _planned_entities(session)
    blueprint = build_blueprint(entities_planned)
    rec = rr.RecordingStream(application_id, recording_id=None)
    if spawn:
        _check_viewer_possible()
        try:
            rr.spawn(connect=False, executable_path=_rerun_executable())
        except Exception as exc:  # the viewer could not be started: say so in one line
            raise ViewerUnavailable(f"cannot start the Rerun viewer ({exc}); use --save RUN.rrd instead") from None
        sinks: list[Any] = [rr.GrpcSink()]
        if save is not None:
            sinks.append(rr.FileSink(str(save)))
        rec.set_sinks(*sinks, default_blueprint=blueprint)
    else:
        assert save is not None
        rec.save(save, default_blueprint=blueprint)
    if session.path is not None:
        rec.send_recording_name(Path(session.path).stem)
    try:
        entities = _log_session(rec, session)
    finally:
        rec.flush()
        rec.disconnect()
    times = [m.log_time for msgs in session.topics.values() for m in msgs]
    duration = (max(times) - min(times)) / 1e9 if times else 0.0
    return ReplayStats(messages=sum(len(m) for m in session.topics.values()), duration_s=duration,
                       entities=tuple(entities), salvage=session.salvage)


def _planned_entities(session: Session) -> list[str]:
    """The top-level entity paths the blueprint lays out (without logging anything)."""
    kinds = _classify(session)
    out = [f"cameras/{_safe(_camera_name(t))}" for t, _ in kinds["image"]]
    out += [f"joints/{_safe(t.strip('/').split('/')[-1])}" for t, _ in kinds["joints"]]
    out += [f"controller/{_safe(t.strip('/').split('/')[-1])}" for t, _ in kinds["controller"]]
    return out


def _rerun_executable() -> str | None:
    candidate = Path(sys.executable).with_name("rerun")
    return str(candidate) if candidate.exists() else None

