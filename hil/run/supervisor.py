"""The safety supervisor between the controller and the driver (one check per period).

Joint limits and the maximum joint step (control/joint_safety), the workspace bound (no tool
point below the table plane minus a margin), and a stale- or black-frame check. A violation raises
`SafetyStop`, which the loop turns into a controlled stop naming the device and the cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.joint_safety import clamp_to_limits, limit_step
from control.kinematics import DHArm, forward_shared
from control.kinematics.tool_height import HEIGHT_ERROR_BOUND, tool_height
from drivers.errors import BenchFault

BLACK_LEVEL = 8
"""A frame none of whose sampled pixels reaches this level (of 255) is black."""
BLACK_SAMPLE_STEP = 8
"""Every this many rows and columns are sampled for the black-frame check (cheap, and a lit scene has
far larger bright regions)."""


class SafetyStop(BenchFault):
    """The bench refused to go on: `device` (what tripped: `supervisor/...`, `camera/...`, `controller`)
    and `cause` (why, with numbers)."""


@dataclass
class Supervisor:
    """Checks every joint command before it reaches the driver."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_step: float
    arm: DHArm
    table_margin: float
    stale_after_s: float
    limit_tolerance: float = 1e-6

    def joints(self, q_target: np.ndarray, q_planned: np.ndarray) -> tuple[np.ndarray, bool]:
        """The command to send: inside the limits, at most `max_step` per joint from `q_planned`
        (where the motion the device already accepted ends); (q, step limited).

        On a device without a queue that is the measured position. A real-time card runs a
        segment or two ahead of its measured position, and bounding against that would throttle
        the arm to a fraction of `max_step`.
        """
        clamped, violations = clamp_to_limits(q_target, self.lower, self.upper, self.names)
        worst = [v for v in violations if abs(v.value - v.limit) > self.limit_tolerance] if violations else None
        if worst:
            raise SafetyStop("supervisor/joint_limits", f"target outside the joint limits: {worst[0]}")
        q_cmd, limited = limit_step(clamped, q_planned, self.max_step)
        floor = -self.table_margin
        # the tool point's height on floats decides when it is clear of the floor by more than its error
        # bound; else (and for the message) forward's exact z, as tool_pose has it, decides
        if tool_height(self.arm, q_cmd.tolist()) >= floor + HEIGHT_ERROR_BOUND:
            return q_cmd, limited
        z = float(forward_shared(self.arm, q_cmd)[2, 3])
        if z < floor:
            raise SafetyStop("supervisor/workspace",
                             f"tool point {z * 1e3:.1f} mm is below the table plane "
                             f"minus {self.table_margin * 1e3:.0f} mm")
        return q_cmd, limited

    def camera(self, name: str, frame_stamp: float | None, now: float, image: np.ndarray | None = None) -> None:
        """Refuse to servo on a frame older than `stale_after_s` (or on none at all), or on a black one
        (every sampled pixel below `BLACK_LEVEL`: a covered lens, a camera that delivers nothing)."""
        if frame_stamp is None:
            raise SafetyStop(f"camera/{name}", "no frame")
        age = now - frame_stamp
        if age > self.stale_after_s:
            raise SafetyStop(f"camera/{name}",
                             f"stale frame: {age * 1e3:.0f} ms old > {self.stale_after_s * 1e3:.0f} ms")
        if image is not None and image.size:
            # one sampled row (the one at or above the middle) is bright in a lit scene: no need to look at the rest
            middle = image.shape[0] // 2 // BLACK_SAMPLE_STEP * BLACK_SAMPLE_STEP
            if int(image[middle, ::BLACK_SAMPLE_STEP].max()) >= BLACK_LEVEL:
                return
            brightest = int(image[::BLACK_SAMPLE_STEP, ::BLACK_SAMPLE_STEP].max())
            if brightest < BLACK_LEVEL:
                raise SafetyStop(f"camera/{name}", f"black frame (brightest sampled pixel {brightest} of 255): "
                                 "lens covered or camera failed")
