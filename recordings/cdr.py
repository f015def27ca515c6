"""CDR bytes of the recordings' two ROS 2 messages, built from per-layout templates.

A JointState or Float64MultiArray of a channel keeps its names and lengths from one period to
the next, so everything but the stamp and the float64 payloads is the same bytes every time.
`JointStateEncoder` and `Float64ArrayEncoder` build those bytes once per layout and then join
the template with the values' raw little-endian bytes. The output is byte for byte what
mcap-ros2-support's dynamic encoder (`serialize_dynamic`) writes for the same message (CDR
little endian, alignment counted after the 4-byte encapsulation header); the tests compare them.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_UINT32 = struct.Struct("<I")


class _Template:
    """Fixed CDR bytes with gaps for float64 arrays: alignment is tracked as the bytes are laid out."""

    def __init__(self, offset: int) -> None:
        self.parts: list[bytes] = []
        self._current = bytearray()
        self._offset = offset  # bytes written after the encapsulation header

    def _align(self, size: int) -> None:
        pad = -self._offset % size
        self._current += b"\x00" * pad
        self._offset += pad

    def uint32(self, value: int) -> None:
        self._align(4)
        self._current += _UINT32.pack(value)
        self._offset += 4

    def string(self, text: str) -> None:
        data = text.encode("utf-8")
        self.uint32(len(data) + 1)
        self._current += data + b"\x00"
        self._offset += len(data) + 1

    def float64_gap(self, count: int) -> None:
        """A float64[] of `count` values: its length here, the values filled in per message."""
        self.uint32(count)
        if count:
            self._align(8)
            self.parts.append(bytes(self._current))
            self._current = bytearray()
            self._offset += 8 * count

    def done(self) -> list[bytes]:
        self.parts.append(bytes(self._current))
        return self.parts


class JointStateEncoder:
    """sensor_msgs/msg/JointState with an empty frame_id and no effort, from raw float64 bytes."""

    def __init__(self) -> None:
        self._layouts: dict[tuple[tuple[str, ...], int, int], list[bytes]] = {}

    def encode(self, t_ns: int, names: tuple[str, ...], position: bytes, velocity: bytes) -> bytes:
        """CDR of one joint state; `position`/`velocity` are little-endian float64 bytes (velocity may be b"")."""
        key = (names, len(position) >> 3, len(velocity) >> 3)
        parts = self._layouts.get(key)
        if parts is None:
            parts = self._layouts[key] = _joint_state_layout(*key)
        stamp = _STAMP.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        if len(parts) == 3:
            return b"".join((_HEADER, stamp, parts[0], position, parts[1], velocity, parts[2]))
        # one gap (the other array is empty, b"") or none
        return b"".join((_HEADER, stamp, parts[0], position, velocity, *parts[1:]))


def _joint_state_layout(names: Sequence[str], positions: int, velocities: int) -> list[bytes]:
    template = _Template(offset=_STAMP.size)
    template.string("")  # header.frame_id
    template.uint32(len(names))
    for name in names:
        template.string(name)
    template.float64_gap(positions)
    template.float64_gap(velocities)
    template.uint32(0)  # effort: none
    return template.done()


class Float64ArrayEncoder:
    """std_msgs/msg/Float64MultiArray with one dimension labelled by the comma-joined names."""

    def __init__(self) -> None:
        self._layouts: dict[tuple[str, int], bytes] = {}

    def encode(self, label: str, values: bytes) -> bytes:
        """CDR of one array; `values` are little-endian float64 bytes."""
        key = (label, len(values) >> 3)
        prefix = self._layouts.get(key)
        if prefix is None:
            prefix = self._layouts[key] = _float64_array_prefix(*key)
        return prefix + values


def _float64_array_prefix(label: str, count: int) -> bytes:
    template = _Template(offset=0)
    template.uint32(1)  # layout.dim: one dimension
    template.string(label)
    template.uint32(count)  # size
    template.uint32(count)  # stride
    template.uint32(0)  # layout.data_offset
    template.float64_gap(count)
    return _HEADER + b"".join(template.done())


__all__ = ["Float64ArrayEncoder", "JointStateEncoder"]
