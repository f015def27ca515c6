"""recordings: every bench run to one MCAP file (schemas, writer, reader, salvage), Rerun replay."""

from recordings.errors import RecordingError
from recordings.reader import (
    ChannelInfo,
    RecordedMessage,
    Recording,
    RecoveryReport,
    read_recording,
    recover_recording,
)
from recordings.recorder import Recorder, software_versions
from recordings.schemas import (
    ARM_FRAMES,
    CAMERA_PARENTS,
    CAMERAS,
    CONTROLLER_GROUPS,
    CONTROLLER_PREFIX,
    EVENTS_TOPIC,
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    JOINT_TOPICS,
    TF_TOPIC,
    camera_topic,
    controller_topic,
    joint_topic,
)

__all__ = [
    "ARM_FRAMES",
    "CAMERAS",
    "CAMERA_PARENTS",
    "CONTROLLER_GROUPS",
    "CONTROLLER_PREFIX",
    "EVENTS_TOPIC",
    "FLOAT64_MULTI_ARRAY",
    "JOINT_STATE",
    "JOINT_TOPICS",
    "TF_TOPIC",
    "ChannelInfo",
    "RecordedMessage",
    "Recorder",
    "Recording",
    "RecordingError",
    "RecoveryReport",
    "camera_topic",
    "controller_topic",
    "joint_topic",
    "read_recording",
    "recover_recording",
    "software_versions",
]
