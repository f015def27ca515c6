"""The bench's two clocks behind one interface: lockstep (simulated time) and real time (the wall clock)."""

from __future__ import annotations

import time

import numpy as np

from drivers.pacing import Pacer


class LockstepClock:
    """Simulated time: each period advances it by Ts; nothing waits."""

    name = "lockstep"
    wall_clock = False
    """True when periods are paced by the wall clock (work outside a period delays the next one)."""

    def __init__(self, ts: float) -> None:
        self.ts = ts
        self.periods = 0

    def now(self) -> float:
        """Bench time of the current period [s]."""
        return self.periods * self.ts

    def start(self) -> None:
        """The loop begins now (a no-op in simulated time)."""

    def tick(self) -> None:
        """End of a period."""
        self.periods += 1

    def stats(self) -> dict[str, float]:
        """No jitter in simulated time."""
        return {}


class RealtimeClock(LockstepClock):
    """A fixed period on the wall clock (`drivers.pacing.Pacer`); counts overruns and records each
    period's start lateness.

    A period that ends more than a whole period late re-anchors the schedule at now: the missed
    periods are skipped, not run back to back, since a burst of commands would overfill a device
    that queues motion (a real-time card refuses the excess as a full queue).
    """

    name = "realtime"
    wall_clock = True

    def __init__(self, ts: float) -> None:
        super().__init__(ts)
        self.pacer = Pacer(ts, clock=time.perf_counter)
        self.lateness: list[float] = []

    @property
    def overruns(self) -> int:
        """Periods that ended after their boundary."""
        return self.pacer.overruns

    def start(self) -> None:
        """Period 0 starts now: assembly time (opening devices) is not counted as an overrun."""
        self.pacer.start(self.periods)

    def tick(self) -> None:
        """Sleep to the next period boundary (or count an overrun)."""
        super().tick()
        self.lateness.append(self.pacer.wait())

    def stats(self) -> dict[str, float]:
        """Overruns and jitter (start lateness) p50, p99 and max [ms]."""
        late = np.array(self.lateness or [0.0]) * 1e3
        return {"overruns": float(self.overruns), "jitter_p50_ms": float(np.percentile(late, 50)),
                "jitter_p99_ms": float(np.percentile(late, 99)), "jitter_max_ms": float(late.max())}
