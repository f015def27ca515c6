"""A test bench's [driver] table for the CAN arm: 5 joints + a gripper (docs/can_arm_profile.md section 8).

Unlike hil/configs/can_5dof.toml every joint has its own drive train, so the tests cover what the
conversion can meet: a fractional gear ([num, den]), inverted directions, coarse and fine encoders.
`can_entry()` is a fresh copy each call; `gripper="digital_output"` puts the jaw on wrist_roll's
digital output instead of a sixth drive, `gripper=None` leaves it out.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

TEST_BENCH = """
[driver]
driver = "can_arm"
bitrate = 1000000
heartbeat_ms = 100
heartbeat_timeout_ms = 350
host_timeout_ms = 500
pdo_timeout = 0.05
boot_timeout = 1.0
state_timeout = 0.5

[[driver.joints]]
name = "base"
node_id = 1
lower = -2.967
upper = 2.967
counts_per_rev = 131072
gear_ratio = 50
max_velocity = 1.0
max_acceleration = 4.0
following_error = 0.05

[[driver.joints]]
name = "shoulder"
node_id = 2
lower = -1.571
upper = 1.571
counts_per_rev = 4096
gear_ratio = [160, 3]
invert_dir = true
max_velocity = 0.8
max_acceleration = 3.0
following_error = 0.05

[[driver.joints]]
name = "elbow"
node_id = 3
lower = -2.356
upper = 2.356
counts_per_rev = 131072
gear_ratio = 100
max_velocity = 0.8
max_acceleration = 3.0
following_error = 0.05

[[driver.joints]]
name = "wrist_pitch"
node_id = 4
lower = -2.094
upper = 2.094
counts_per_rev = 65536
gear_ratio = 50
invert_dir = true
max_velocity = 1.2
max_acceleration = 5.0
following_error = 0.05

[[driver.joints]]
name = "wrist_roll"
node_id = 5
lower = -3.14
upper = 3.14
counts_per_rev = 131072
gear_ratio = 50
max_velocity = 1.5
max_acceleration = 6.0
following_error = 0.05

[driver.gripper]
kind = "drive"
node_id = 6
counts_per_rev = 4096
gear_ratio = 1
open = 0.0
closed = 1.2
max_velocity = 6.0
max_acceleration = 60.0
"""

_TABLE: dict[str, Any] = tomllib.loads(TEST_BENCH)["driver"]

OUTPUT_GRIPPER: dict[str, Any] = {"kind": "digital_output", "joint": "wrist_roll", "close_time": 0.4}


def can_entry(gripper: str | None = "drive") -> dict[str, Any]:
    """A fresh copy of the test bench's [driver] table, with the gripper of kind `gripper` (None: none)."""
    entry = copy.deepcopy(_TABLE)
    if gripper is None:
        del entry["gripper"]
    elif gripper == "digital_output":
        entry["gripper"] = dict(OUTPUT_GRIPPER)
    return entry
