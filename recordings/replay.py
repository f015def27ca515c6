"""Replay a recorded session in Rerun: cameras, the arm in 3-D, controller time series, events.

`replay_to_rerun(recording, save=..., spawn=...)` logs a recording on two timelines, `period`
(the control period index, MCAP `sequence`) and `sim_time` (the run clock, MCAP log_time), and
sends a curated blueprint with it. A recording from `load_recording` (`recordings.raw.read_raw`:
undecoded) is decoded in columns, the joint-state and controller channels in bulk
(`recordings.columns`); one from `read_recording`, or a hand-made `Session`, is taken message by
message into the same columns. Time series go in columns (`send_columns`), never row by row.
Camera frames stay encoded.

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
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from recordings.columns import Columns, from_messages, from_raw
from recordings.errors import RecordingError
from recordings.raw import RawRecording, read_raw
from recordings.reader import Recording
from recordings.replay_entities import EntityLog, joint_order, safe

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


def load_recording(path: str | os.PathLike[str], *, recover: bool = False) -> RawRecording:
    """Read a recording for replay, undecoded (`recordings.raw.read_raw`; RecordingError in one line)."""
    return read_raw(path, recover=recover)


def as_session(recording: Recording | Session) -> Session:
    """What replay needs of a Recording: messages per topic in log-time order, metadata, salvage."""
    if isinstance(recording, Session):
        return recording
    # read_recording already orders each topic by (log time, sequence)
    topics = {topic: [Message(m.log_time_ns, m.sequence, m.message) for m in msgs]
              for topic, msgs in recording.messages.items()}
    return Session(topics, dict(recording.metadata), dict(recording.attachments), recording.salvage, recording.path)


@dataclass(frozen=True)
class _Replayable:
    columns: Columns
    metadata: dict[str, dict[str, str]]
    salvage: str | None
    path: Path | None


def _replayable(recording: Recording | Session | RawRecording) -> _Replayable:
    if isinstance(recording, RawRecording):
        columns, undecodable = from_raw(recording, recover=recording.recover)
        return _Replayable(columns, recording.metadata, recording.salvage(undecodable), recording.path)
    session = as_session(recording)
    return _Replayable(from_messages(session.topics), session.metadata, session.salvage, session.path)


# --------------------------------------------------------------------------------------------
# Logging


def _camera_name(topic: str) -> str:
    parts = [p for p in topic.split("/") if p and p not in ("camera", "cameras", "image", "compressed")]
    return parts[0] if parts else "camera"


def _group(topic: str) -> str:
    return safe(topic.strip("/").split("/")[-1])


def _literal(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return None


def _run_value(metadata: dict[str, dict[str, str]], *keys: str) -> Any:
    """A value of the run metadata (flattened keys: "table.centre" also matches "scenario.table.centre")."""
    run = metadata.get("run", {})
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


def _log_scene(rec: rr.RecordingStream, metadata: dict[str, dict[str, str]]) -> list[str]:
    """The table (run metadata table.centre/size, else the default work cell) and any objects/targets."""
    cx, cy = _pair(_run_value(metadata, "table.centre", "table.center"), _TABLE_CENTRE)
    sx, sy = _pair(_run_value(metadata, "table.size"), _TABLE_SIZE)
    rec.log("world/table", rr.Boxes3D(centers=[(cx, cy, -_TABLE_THICKNESS / 2)], sizes=[(sx, sy, _TABLE_THICKNESS)],
                                      colors=[(170, 190, 205)], fill_mode="solid"), static=True)
    entities = ["world/table"]
    for key in ("objects", "targets"):
        items = _run_value(metadata, key)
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


def _check_viewer_possible() -> None:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerUnavailable("no display for the Rerun viewer (DISPLAY/WAYLAND_DISPLAY unset); "
                          "use --save RUN.rrd and open it where a viewer runs")


def _log_session(rec: rr.RecordingStream, replayable: _Replayable) -> list[str]:
    kinds = replayable.columns.kinds
    log = EntityLog(rec)
    entities: list[str] = []
    cameras = set()
    for topic, columns in kinds["image"]:
        camera = safe(_camera_name(topic))
        cameras.add(camera)
        log.images(f"cameras/{camera}", columns)
        entities.append(f"cameras/{camera}")
    order = joint_order([columns for _topic, columns in kinds["joints"]])
    for topic, columns in kinds["joints"]:
        kind = _group(topic)
        log.joints(kind, columns, order)
        entities.append(f"joints/{kind}")
    for topic, columns in kinds["controller"]:
        group = _group(topic)
        log.controller(group, columns)
        entities.append(f"controller/{group}")
        if group.startswith("detection"):
            camera = "gripper" if "gripper" in group else "overhead"
            if camera in cameras and log.detections(f"cameras/{camera}/detections/{group}", columns):
                entities.append(f"cameras/{camera}/detections/{group}")
    for _topic, columns in kinds["tf"]:
        entities += log.tf(columns)
    entities += _log_scene(rec, replayable.metadata)
    for _topic, columns in kinds["log"]:
        entities += log.events(columns)
    return entities


def replay_to_rerun(recording: Recording | Session | RawRecording, *, save: Path | None = None, spawn: bool = False,
                    application_id: str = "visual-servo-hil") -> ReplayStats:
    """Log a recording to Rerun with the curated blueprint: into a .rrd (`save`) and/or a spawned viewer."""
    if save is None and not spawn:
        raise ValueError("replay_to_rerun needs save=PATH or spawn=True")
    replayable = _replayable(recording)
    blueprint = build_blueprint(_planned_entities(replayable.columns))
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
    if replayable.path is not None:
        rec.send_recording_name(Path(replayable.path).stem)
    try:
        entities = _log_session(rec, replayable)
    finally:
        rec.flush()
        rec.disconnect()
    return ReplayStats(messages=replayable.columns.messages, duration_s=replayable.columns.duration_s,
                       entities=tuple(entities), salvage=replayable.salvage)


def _planned_entities(columns: Columns) -> list[str]:
    """The top-level entity paths the blueprint lays out (without logging anything)."""
    kinds = columns.kinds
    out = [f"cameras/{safe(_camera_name(t))}" for t, _ in kinds["image"]]
    out += [f"joints/{_group(t)}" for t, _ in kinds["joints"]]
    out += [f"controller/{_group(t)}" for t, _ in kinds["controller"]]
    return out


def _rerun_executable() -> str | None:
    candidate = Path(sys.executable).with_name("rerun")
    return str(candidate) if candidate.exists() else None

