"""Message bytes of a recording's channels, made on the recorder's writer thread.

`MessageEncoder` turns what the control thread queued (an image array, 4x4 frames, an event,
joint or internals values as raw float64 bytes) into the bytes of a message on its channel:
JPEG/PNG inside foxglove.CompressedImage, foxglove.FrameTransforms and foxglove.Log (protobuf),
JointState and Float64MultiArray (CDR, from `recordings.cdr` templates). Channels are
registered on first use through `recordings.schemas.ChannelRegistry`, so the file's schemas
and encodings are the channel contract's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.timestamp_pb2 import Timestamp

from recordings.cdr import Float64ArrayEncoder, JointStateEncoder
from recordings.schemas import (
    EVENTS_TOPIC,
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    LOG_LEVELS,
    TF_TOPIC,
    ChannelRegistry,
    camera_frame,
)


def _timestamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 1e-300))
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 1e-300))
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 1e-300))
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[3] < 0.0 else 1.0
    return (sign * q[0] / norm, sign * q[1] / norm, sign * q[2] / norm, sign * q[3] / norm)


class MessageEncoder:
    """Encodes queued payloads as (channel id, message bytes); one per recording, writer thread only."""

    def __init__(self, registry: ChannelRegistry, image_format: str, jpeg_quality: int) -> None:
        self._registry = registry
        self._image_format = image_format
        self._image_ext = ".jpg" if image_format == "jpeg" else ".png"
        self._image_params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if image_format == "jpeg" else []
        self._joint_states = JointStateEncoder()
        self._arrays = Float64ArrayEncoder()
        self._ids: dict[str, int] = {}  # topic -> channel id, for the CDR channels

    def image(self, topic: str, t_ns: int, image: np.ndarray) -> tuple[int, bytes]:
        """A camera frame, compressed, in foxglove.CompressedImage (frame id "<camera>_camera")."""
        channel = self._registry.protobuf(topic, CompressedImage)
        ok, data = cv2.imencode(self._image_ext, image, self._image_params)
        if not ok:
            raise ValueError(f"{self._image_format} encoding failed")
        message = CompressedImage(timestamp=_timestamp(t_ns), frame_id=camera_frame(topic), data=data.tobytes(),
                                  format=self._image_format)
        return channel.channel_id, message.SerializeToString()

    def transforms(self, t_ns: int, frames: Sequence[tuple[str, str, np.ndarray]]) -> tuple[int, bytes]:
        """Frame poses (parent, child, 4x4) in one foxglove.FrameTransforms, each stamped `t_ns`."""
        channel = self._registry.protobuf(TF_TOPIC, FrameTransforms)
        stamp = _timestamp(t_ns)
        message = FrameTransforms()
        for parent, child, m in frames:
            x, y, z, w = quaternion(m[:3, :3])
            tf = message.transforms.add()
            tf.timestamp.CopyFrom(stamp)
            tf.parent_frame_id = parent
            tf.child_frame_id = child
            tf.translation.x, tf.translation.y, tf.translation.z = m[:3, 3].tolist()
            tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = x, y, z, w
        return channel.channel_id, message.SerializeToString()

    def log(self, t_ns: int, level: str, source: str, text: str) -> tuple[int, bytes]:
        """An event in foxglove.Log."""
        channel = self._registry.protobuf(EVENTS_TOPIC, Log)
        message = Log(timestamp=_timestamp(t_ns), level=LOG_LEVELS[level], name=source, message=text)
        return channel.channel_id, message.SerializeToString()

    def joint_state(self, topic: str, t_ns: int, names: tuple[str, ...], position: bytes,
                    velocity: bytes) -> tuple[int, bytes]:
        """A JointState (CDR); positions and velocities as little-endian float64 bytes."""
        channel_id = self._ids.get(topic)
        if channel_id is None:
            channel_id = self._ids[topic] = self._registry.ros2(topic, JOINT_STATE).channel_id
        return channel_id, self._joint_states.encode(t_ns, names, position, velocity)

    def internals(self, topic: str, label: str | None, values: bytes) -> tuple[int, bytes]:
        """A Float64MultiArray (CDR); `label` None labels the elements "0", "1", ..."""
        channel_id = self._ids.get(topic)
        if channel_id is None:
            channel_id = self._ids[topic] = self._registry.ros2(topic, FLOAT64_MULTI_ARRAY).channel_id
        if label is None:
            label = ",".join(map(str, range(len(values) >> 3)))
        return channel_id, self._arrays.encode(label, values)


__all__ = ["MessageEncoder", "quaternion"]
