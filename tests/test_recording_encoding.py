"""The recorder's own CDR templates write what mcap-ros2-support's encoder writes, byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
from mcap_ros2._dynamic import serialize_dynamic

from recordings.cdr import Float64ArrayEncoder, JointStateEncoder
from recordings.schemas import FLOAT64_MULTI_ARRAY, FLOAT64_MULTI_ARRAY_MSGDEF, JOINT_STATE, JOINT_STATE_MSGDEF

_NAMES = [(), ("a",), ("j1", "j2", "j3", "j4", "j5"), ("ab", "abc", "abcd", "é", ""),
          tuple(f"joint{i}" for i in range(7))]


@pytest.mark.parametrize("names", _NAMES)
@pytest.mark.parametrize(("with_positions", "with_velocities"),
                         [(True, True), (True, False), (False, True), (False, False)])
def test_joint_state_bytes_match_the_dynamic_encoder(names: tuple[str, ...], with_positions: bool,
                                                     with_velocities: bool) -> None:
    reference = serialize_dynamic(JOINT_STATE, JOINT_STATE_MSGDEF)[JOINT_STATE]
    encoder = JointStateEncoder()
    rng = np.random.default_rng(len(names))
    for t_ns in (0, 1_234_567_891, 10**12 + 5):
        q = rng.normal(size=len(names) if with_positions else 0)
        dq = rng.normal(size=len(names) if with_velocities else 0)
        expected = reference({"header": {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": ""},
                              "name": list(names), "position": q.tolist(), "velocity": dq.tolist(), "effort": []})
        assert encoder.encode(t_ns, names, q.tobytes(), dq.tobytes()) == expected


@pytest.mark.parametrize(("label", "count"), [("", 0), ("a", 1), ("e_u,e_v,norm", 3), ("0,1,2,3,4", 5), ("xy", 2),
                                          ("abc", 4), ("target,measured", 2)])
def test_float64_array_bytes_match_the_dynamic_encoder(label: str, count: int) -> None:
    reference = serialize_dynamic(FLOAT64_MULTI_ARRAY, FLOAT64_MULTI_ARRAY_MSGDEF)[FLOAT64_MULTI_ARRAY]
    encoder = Float64ArrayEncoder()
    for seed in range(2):
        values = np.random.default_rng(seed).normal(size=count)
        expected = reference({"layout": {"dim": [{"label": label, "size": count, "stride": count}], "data_offset": 0},
                              "data": values.tolist()})
        assert encoder.encode(label, values.tobytes()) == expected
