"""Where a run's wall time goes: the seconds spent in each stage of the control period.

The loop times each stage it calls (`with stages.timing("vision"):`, or `add` for a span it timed
itself); what is left of the wall time is `other` (the job between tasks, the clock's waits). The
stages are the ones `hil bench` reports as shares of the period: render (the emulated cameras; a
physical camera's grab), vision (the detector), driver (the device exchange of `write` and `read`),
control (controller step, IK, supervisor), plant (the world and the truth it is judged on) and
recording. Timing costs two `perf_counter` calls a stage, about 0.2 us.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

STAGES: tuple[str, ...] = ("render", "vision", "driver", "control", "plant", "recording")
"""The timed stages, in the order of the period."""


class StageTimes:
    """Seconds per stage, accumulated over a run."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(STAGES, 0.0)

    def add(self, stage: str, seconds: float) -> None:
        """`seconds` more spent in `stage` (one of `STAGES`)."""
        self.seconds[stage] += seconds

    @contextmanager
    def timing(self, stage: str) -> Iterator[None]:
        """Time the block as `stage`."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] += time.perf_counter() - start

    def summary(self, wall_s: float) -> dict[str, float]:
        """Seconds per stage and `other` (the rest of `wall_s`), rounded to the millisecond."""
        timed = sum(self.seconds.values())
        return {**{k: round(v, 3) for k, v in self.seconds.items()}, "other": round(max(0.0, wall_s - timed), 3)}
