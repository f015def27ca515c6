"""The replay's entities: each kind of topic's columns (`recordings.columns`) logged to a Rerun stream.

Everything goes in as columns (`send_columns`) on two timelines, `period` (the control period
index, MCAP sequence) and `sim_time` (the run clock, MCAP log time); camera frames stay encoded
(`EncodedImage` with the recorded JPEG/PNG bytes). Entity paths are listed in `recordings.replay`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
import rerun as rr

from recordings.columns import ArrayColumns, FrameColumns, JointColumns, MessageColumns, Stamps
from recordings.tf_columns import FrameSeries

#: foxglove.Log level -> Rerun TextLogLevel
_LOG_LEVELS = {0: "UNKNOWN", 1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "CRITICAL"}

#: one colour per joint, shared by its commanded, measured and target series
_JOINT_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                  (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
_SERIES_WIDTH = {"measured": 2.5, "commanded": 1.0, "target": 1.0}

#: camera frames per send_columns call: a long run becomes many moderate chunks, not one huge one
_IMAGE_BATCH = 32

_DET_LABEL = re.compile(r"^(u|v|w|h|x|y|width|height)(?:_?(\d+))?$")


def safe(name: str) -> str:
    """An entity-path part made of a topic or frame name."""
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name) or "_"


def _media_type(fmt: str) -> str:
    fmt = fmt.lower().strip()
    if "/" in fmt:
        return fmt
    return {"jpg": "image/jpeg", "jpeg": "image/jpeg", "png": "image/png"}.get(fmt, f"image/{fmt}")


def joint_order(topics: Sequence[JointColumns]) -> list[str]:
    """Every joint-state topic's joint names, in order of first appearance (topic by topic)."""
    order: list[str] = []
    for columns in topics:
        order += [n for n in columns.names() if n not in order]
    return order


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n x 3 x 3) of unit quaternions (n x 4, x y z w); a zero quaternion is taken as is."""
    norm = np.linalg.norm(q, axis=1)
    x, y, z, w = (q / np.where(norm == 0.0, 1.0, norm)[:, None]).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)


class _Tree:
    """The frame tree of /tf: entity paths under world/ and chains of parents."""

    def __init__(self, frames: dict[str, FrameSeries]) -> None:
        self.parent = {child: series.parent for child, series in frames.items()}
        self._paths: dict[str, str] = {}

    def path_of(self, frame: str, depth: int = 0) -> str:
        """The entity path of a frame: its chain of parents under world/."""
        if frame not in self._paths:
            up = self.parent.get(frame)
            if up is None or depth > 64:
                self._paths[frame] = "world" if frame == "world" else f"world/{safe(frame)}"
            else:
                self._paths[frame] = f"{self.path_of(up, depth + 1)}/{safe(frame)}"
        return self._paths[frame]

    def chain(self, frame: str) -> list[str]:
        """The frame and its parents, root first."""
        out = [frame]
        while out[-1] in self.parent and len(out) < 64:
            out.append(self.parent[out[-1]])
        return out[::-1]


def _link_origins(frames: dict[str, FrameSeries], links: list[str], rows: int) -> np.ndarray:
    """Per message row, the origins of `links[1:]` composed from the root, each frame at its latest pose so far
    (identity before it first appears): (rows, len(links), 3)."""
    rotation = np.broadcast_to(np.eye(3), (rows, 3, 3)).copy()
    origin = np.zeros((rows, 3))
    points = [origin]
    for frame in links[1:]:
        series = frames[frame]
        latest = np.searchsorted(series.rows, np.arange(rows), side="right") - 1
        seen = latest >= 0
        step_r = np.broadcast_to(np.eye(3), (rows, 3, 3)).copy()
        step_t = np.zeros((rows, 3))
        step_r[seen] = _quat_matrices(series.rotation)[latest[seen]]
        step_t[seen] = series.translation[latest[seen]]
        origin = origin + np.einsum("nij,nj->ni", rotation, step_t)
        rotation = rotation @ step_r
        points.append(origin)
    return np.stack(points, axis=1)


class EntityLog:
    """Logs a replay's columns to one Rerun stream; each distinct set of rows gets its index columns built once
    (the joint states, most controller groups and the frames of a run share one)."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self._times: dict[tuple[bytes, bytes], list[rr.TimeColumn]] = {}

    def times(self, stamps: Stamps) -> list[rr.TimeColumn]:
        """The `period` and `sim_time` index columns of some rows."""
        key = (stamps.period.tobytes(), stamps.time_ns.tobytes())
        made = self._times.get(key)
        if made is None:
            made = self._times[key] = [
                rr.TimeColumn("period", sequence=stamps.period),
                rr.TimeColumn("sim_time", duration=stamps.time_ns.astype("timedelta64[ns]"))]
        return made

    def images(self, entity: str, columns: MessageColumns) -> None:
        """Camera frames as EncodedImage, their bytes as recorded."""
        msgs = columns.messages
        for start in range(0, len(msgs), _IMAGE_BATCH):
            batch = msgs[start:start + _IMAGE_BATCH]
            rows = np.arange(start, start + len(batch))
            frames = rr.EncodedImage.columns(blob=[bytes(m.data) for m in batch],
                                             media_type=[_media_type(m.format) for m in batch])
            self.rec.send_columns(entity, indexes=self.times(columns.stamps.take(rows)), columns=frames)

    def joints(self, kind: str, columns: JointColumns, order: list[str]) -> None:
        """A joint-state topic as Scalars, one series per joint of `order` (NaN where a message lacks it)."""
        index = {name: i for i, name in enumerate(order)}
        values = np.full((len(columns.stamps), len(order)), np.nan)
        for block in columns.blocks:
            for j, name in enumerate(block.key[:block.values.shape[1]]):
                values[block.rows, index[name]] = block.values[:, j]
        entity = f"joints/{kind}"
        width = _SERIES_WIDTH.get(kind, 1.5)
        self.rec.log(entity, rr.SeriesLines(colors=[_JOINT_COLOURS[i % len(_JOINT_COLOURS)] for i in range(len(order))],
                                       names=[f"{name} {kind}" for name in order],
                                       widths=[width] * len(order)), static=True)
        self.rec.send_columns(entity, indexes=self.times(columns.stamps), columns=rr.Scalars.columns(scalars=values))

    def controller(self, group: str, columns: ArrayColumns) -> None:
        """A controller group as Scalars, one series per label (and "<group>[i]" past them)."""
        labels = columns.labels
        width = max(len(labels), columns.values.shape[1])
        names = labels + [f"{group}[{i}]" for i in range(len(labels), width)]
        values = np.full((len(columns.stamps), width), np.nan)
        values[:, :columns.values.shape[1]] = columns.values
        entity = f"controller/{group}"
        self.rec.log(entity, rr.SeriesLines(names=names[:width]), static=True)
        self.rec.send_columns(entity, indexes=self.times(columns.stamps), columns=rr.Scalars.columns(scalars=values))

    def detections(self, entity: str, columns: ArrayColumns) -> bool:
        """Draw a detections group over its camera: u,v[,w,h] per detection (suffixes 0, 1, ...)."""
        fields: dict[str, dict[str, int]] = {}
        for col, label in enumerate(columns.labels):
            match = _DET_LABEL.match(label)
            if match:
                key = {"x": "u", "y": "v", "width": "w", "height": "h"}.get(match[1], match[1])
                fields.setdefault(match[2] or "", {})[key] = col
        dets = [d for d in fields.values() if "u" in d and "v" in d]
        if not dets:
            return False
        boxes = all("w" in d and "h" in d for d in dets)
        rows, width = columns.values.shape
        padded = np.full((rows, width + 1), np.nan)  # the last column: NaN for a label past every row's data
        padded[:, :width] = columns.values

        def column(d: dict[str, int], key: str) -> np.ndarray:
            return padded[:, min(d[key], width)]

        centres = np.stack([np.stack([column(d, "u"), column(d, "v")], axis=1) for d in dets], axis=1)
        fields_of = [np.stack([column(d, k) for k in ("u", "v", "w", "h") if k in d], axis=1) for d in dets]
        seen = np.stack([np.isfinite(f).all(axis=1) for f in fields_of], axis=1)  # (rows, detections) all finite
        lengths = seen.sum(axis=1)
        if boxes:
            sizes = np.stack([np.stack([column(d, "w"), column(d, "h")], axis=1) for d in dets], axis=1)
            array = rr.Boxes2D.columns(centers=centres[seen].reshape(-1, 2), half_sizes=sizes[seen].reshape(-1, 2) / 2)
        else:
            array = rr.Points2D.columns(positions=centres[seen].reshape(-1, 2))
        self.rec.log(entity, rr.Boxes2D.from_fields(colors=[(0, 255, 0)]) if boxes else rr.Points2D.from_fields(
            colors=[(0, 255, 0)], radii=[4.0]), static=True)
        self.rec.send_columns(entity, indexes=self.times(columns.stamps), columns=array.partition(lengths.tolist()))
        return True

    def events(self, columns: MessageColumns) -> list[str]:
        """/events as TextLog, one entity per source."""
        by_source: dict[str, list[int]] = {}
        for row, m in enumerate(columns.messages):
            by_source.setdefault(m.name or "unknown", []).append(row)
        entities = []
        for source, rows in by_source.items():
            entity = f"events/{safe(source)}"
            group = [columns.messages[r] for r in rows]
            texts = rr.TextLog.columns(text=[m.message for m in group],
                                       level=[_LOG_LEVELS.get(int(m.level), "INFO") for m in group])
            self.rec.send_columns(entity, indexes=self.times(columns.stamps.take(np.array(rows))), columns=texts)
            entities.append(entity)
        return entities

    def tf(self, columns: FrameColumns) -> list[str]:
        """/tf as a Transform3D entity hierarchy under world/, and a line strip through the arm."""
        tree = _Tree(columns.frames)
        entities = []
        for frame, series in columns.frames.items():
            entity = tree.path_of(frame)
            self.rec.log(entity, rr.TransformAxes3D(axis_length=0.04), static=True)
            poses = rr.Transform3D.columns(translation=series.translation, quaternion=series.rotation)
            self.rec.send_columns(entity, indexes=self.times(columns.stamps.take(series.rows)), columns=poses)
            entities.append(entity)

        # The arm: the longest chain from a root, camera frames left out.
        arm_frames = [f for f in columns.frames if "camera" not in f]
        if not arm_frames:
            return entities
        links = max((tree.chain(f) for f in arm_frames), key=len)
        if len(links) < 3:
            return entities
        strips = _link_origins(columns.frames, links, len(columns.stamps))
        entity = f"{tree.path_of(links[0])}/arm"
        self.rec.log(entity, rr.LineStrips3D.from_fields(colors=[(230, 230, 230)], radii=[0.008]), static=True)
        self.rec.send_columns(entity, indexes=self.times(columns.stamps),
                              columns=rr.LineStrips3D.columns(strips=list(strips)))
        entities.append(entity)
        return entities


__all__ = ["EntityLog", "joint_order", "safe"]
