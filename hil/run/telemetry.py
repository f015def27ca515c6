"""What the loop records each period, on the recordings' channel contract, stamped with the period and time."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from control.controllers import Internal
from drivers import JointState
from hil.run.clocks import LockstepClock
from recordings import CONTROLLER_GROUPS, Recorder


class Telemetry:
    """The run's recorder bound to its clock: every entry carries the current period index and time."""

    def __init__(self, recorder: Recorder, clock: LockstepClock, joint_names: Sequence[str],
                 record_every: int) -> None:
        self.recorder, self.clock, self.names, self.record_every = recorder, clock, tuple(joint_names), record_every

    def log(self, level: str, source: str, message: str) -> None:
        """An /events entry."""
        self.recorder.log(self.clock.periods, self.clock.now(), level, source, message)

    def internals(self, items: Iterable[Internal]) -> None:
        """A controller's named internals, one /controller/<group> message each."""
        period, now = self.clock.periods, self.clock.now()
        for item in items:  # the names as the tuple they are: the recorder compares them to the group's at once
            self.recorder.internals(item.group, period, now, item.names, item.values)

    def gripper_frame(self, age_s: float, shift_px: float) -> None:
        """How old the gripper frame a controller used was, and how far latency compensation moved it."""
        self.recorder.internals("gripper_frame", self.clock.periods, self.clock.now(),
                                list(CONTROLLER_GROUPS["gripper_frame"] or ()), [age_s, shift_px])

    def image(self, camera: str, image: np.ndarray) -> None:
        """A camera image."""
        self.recorder.image(camera, self.clock.periods, self.clock.now(), image)

    def images_due(self) -> tuple[str, ...]:
        """The cameras whose image is recorded this period: the gripper camera's every `record_every`
        periods, the overhead one's ten times rarer."""
        period = self.clock.periods
        if period % self.record_every:
            return ()
        return ("gripper", "overhead") if period % (self.record_every * 10) == 0 else ("gripper",)

    def period(self, q_target: np.ndarray, q_cmd: np.ndarray, state: JointState, jaw_target: float,
               frames: list[tuple[str, str, np.ndarray]]) -> None:
        """One period's joints (target, commanded, measured), gripper and frames."""
        rec, period, t = self.recorder, self.clock.periods, self.clock.now()
        rec.joint_state("commanded", period, t, self.names, q_cmd)
        rec.joint_state("target", period, t, self.names, q_target)
        rec.joint_state("measured", period, t, self.names, state.positions, state.velocities)
        rec.internals("gripper", period, t, list(CONTROLLER_GROUPS["gripper"] or ()),
                      [jaw_target, math.nan if state.gripper is None else state.gripper])
        rec.transforms(period, t, frames)
