"""The channel contract of a bench recording: topics, schemas, encodings, and their registration.

One MCAP file holds two kinds of channel, registered on one low-level `mcap.writer.Writer`:

- protobuf channels (foxglove schemas from `foxglove-schemas-protobuf`, the schema record being
  the FileDescriptorSet built by `mcap_protobuf.schema.build_file_descriptor_set`);
- ROS 2 channels (a `ros2msg` schema text, CDR data encoded by `mcap-ros2-support`'s dynamic
  encoder, the same one `mcap_ros2.writer.Writer` uses).

Topics (the contract; `recordings.replay` and `hil inspect` read files by it):

    /camera/<camera>/image    foxglove.CompressedImage   protobuf  (frame_id "<camera>_camera")
    /tf                       foxglove.FrameTransforms   protobuf
    /events                   foxglove.Log               protobuf
    /joints/<role>            sensor_msgs/msg/JointState ros2msg/cdr  (commanded, measured, target)
    /controller/<group>       std_msgs/msg/Float64MultiArray ros2msg/cdr (layout.dim[0].label names)

Every message: log_time = publish_time = the run's clock in ns, sequence = the control period.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set
from mcap_ros2._dynamic import serialize_dynamic  # private on purpose: see ChannelRegistry.ros2

#: camera name -> image topic, and the frame its images are in
CAMERAS: dict[str, str] = {"overhead": "/camera/overhead/image", "gripper": "/camera/gripper/image"}
TF_TOPIC = "/tf"
EVENTS_TOPIC = "/events"
#: joint-state role -> topic
JOINT_TOPICS: dict[str, str] = {
    "commanded": "/joints/commanded",
    "measured": "/joints/measured",
    "target": "/joints/target",
}
CONTROLLER_PREFIX = "/controller/"
#: the controller groups a bench run records (any other valid group name is accepted too)
CONTROLLER_GROUPS: dict[str, tuple[str, ...] | None] = {
    "image_error": ("e_u", "e_v", "norm"),
    "world_error": ("e_x", "e_y", "e_z", "norm"),
    "reactive_velocity": ("vx", "vy", "vz", "omega"),
    "orientation": ("theta_c", "theta_s", "e_theta"),
    "task_state": ("state_index", "periods_in_state"),
    "gripper": ("target", "measured"),  # jaw closure, 0 open .. 1 closed
    "gripper_frame": ("age_s", "shift_px"),  # frame age when used; latency compensation's pixel shift
    "ibvs_singular_values": None,  # variable length
}
#: arm link frames, parent to child, and the camera frames' parents
ARM_FRAMES: tuple[str, ...] = ("base", "link1", "link2", "link3", "link4", "link5", "tool")
CAMERA_PARENTS: dict[str, str] = {"overhead_camera": "world", "gripper_camera": "tool"}
LOG_LEVELS: dict[str, int] = {
    "DEBUG": Log.DEBUG,
    "INFO": Log.INFO,
    "WARNING": Log.WARNING,
    "ERROR": Log.ERROR,
    "FATAL": Log.FATAL,
}

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"

_SEPARATOR = "=" * 80
JOINT_STATE_MSGDEF = f"""\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{_SEPARATOR}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEPARATOR}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
FLOAT64_MULTI_ARRAY_MSGDEF = f"""\
std_msgs/MultiArrayLayout layout
float64[] data
{_SEPARATOR}
MSG: std_msgs/MultiArrayLayout
std_msgs/MultiArrayDimension[] dim
uint32 data_offset
{_SEPARATOR}
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
"""
ROS2_MSGDEFS: dict[str, str] = {JOINT_STATE: JOINT_STATE_MSGDEF, FLOAT64_MULTI_ARRAY: FLOAT64_MULTI_ARRAY_MSGDEF}

_GROUP_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_CAMERA_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def camera_topic(camera: str) -> str:
    """Image topic of a camera name ("overhead" -> "/camera/overhead/image"); a topic passes through."""
    if camera.startswith("/camera/") and camera.endswith("/image"):
        return camera
    if camera in CAMERAS:
        return CAMERAS[camera]
    if not _CAMERA_NAME.fullmatch(camera):
        raise ValueError(f"camera {camera!r} is neither a camera name nor a /camera/<name>/image topic")
    return f"/camera/{camera}/image"


def camera_frame(topic: str) -> str:
    """Frame id of a camera's images: "/camera/overhead/image" -> "overhead_camera"."""
    return topic.removeprefix("/camera/").removesuffix("/image") + "_camera"


def joint_topic(role_or_topic: str) -> str:
    """Joint-state topic of a role ("measured" -> "/joints/measured"); a /joints/ topic passes through."""
    if role_or_topic in JOINT_TOPICS:
        return JOINT_TOPICS[role_or_topic]
    if role_or_topic in JOINT_TOPICS.values():
        return role_or_topic
    raise ValueError(f"joint-state topic {role_or_topic!r}: choose from {', '.join(JOINT_TOPICS)}")


def controller_topic(group: str) -> str:
    """Topic of a controller-internals group ("image_error" -> "/controller/image_error")."""
    if not _GROUP_NAME.fullmatch(group):
        raise ValueError(f"controller group {group!r} is not a name of letters, digits and underscores")
    return CONTROLLER_PREFIX + group


@dataclass(frozen=True)
class Channel:
    """One registered channel: its MCAP id and the function turning a payload into message bytes."""

    topic: str
    channel_id: int
    schema_name: str
    encode: Callable[[Any], bytes]


class ChannelRegistry:
    """Registers schemas (once each) and channels (once per topic) on one MCAP writer."""

    def __init__(self, writer: McapWriter) -> None:
        self._writer = writer
        self._schema_ids: dict[str, int] = {}
        self._ros2_encoders: dict[str, Callable[[Any], bytes]] = {}
        self._channels: dict[str, Channel] = {}

    def protobuf(self, topic: str, message_class: Any) -> Channel:
        """The protobuf channel of a topic, registering its schema and channel on first use."""
        schema_name: str = message_class.DESCRIPTOR.full_name
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schema_ids.get(schema_name)
            if schema_id is None:
                data = build_file_descriptor_set(message_class).SerializeToString()
                schema_id = self._writer.register_schema(schema_name, SchemaEncoding.Protobuf, data)
                self._schema_ids[schema_name] = schema_id
            channel_id = self._writer.register_channel(topic, MessageEncoding.Protobuf, schema_id)
            channel = Channel(topic, channel_id, schema_name, lambda message: message.SerializeToString())
            self._channels[topic] = channel
        elif channel.schema_name != schema_name:
            raise ValueError(f"topic {topic} carries {channel.schema_name}, not {schema_name}")
        return channel

    def ros2(self, topic: str, datatype: str) -> Channel:
        """The ROS 2 (CDR) channel of a topic for one of ROS2_MSGDEFS' datatypes."""
        # mcap_ros2._dynamic is private, on purpose: the public mcap_ros2.writer.Writer owns its
        # own mcap Writer (profile "ros2") and has no flush, so it cannot share one file with the
        # protobuf channels nor close chunks by log time. serialize_dynamic is the encoder that
        # writer itself uses; the round-trip tests fail if a release of mcap-ros2-support changes it.
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schema_ids.get(datatype)
            if schema_id is None:
                msgdef = ROS2_MSGDEFS[datatype]
                schema_id = self._writer.register_schema(datatype, SchemaEncoding.ROS2, msgdef.encode())
                self._schema_ids[datatype] = schema_id
                self._ros2_encoders[datatype] = serialize_dynamic(datatype, msgdef)[datatype]
            channel_id = self._writer.register_channel(topic, MessageEncoding.CDR, schema_id)
            channel = Channel(topic, channel_id, datatype, self._ros2_encoders[datatype])
            self._channels[topic] = channel
        elif channel.schema_name != datatype:
            raise ValueError(f"topic {topic} carries {channel.schema_name}, not {datatype}")
        return channel

