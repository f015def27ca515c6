"""Wall-clock pacing at a fixed period: the one implementation every caller uses.

A host that streams commands to a device running on its own clock (a real-time pulse card, servos,
a real arm) must send one per period: sent back to back they overfill a queueing device (the pulse
card refuses the excess with QUEUE_FULL) or jump a servo. `Pacer.wait()` sleeps to the next period
boundary t0 + k Ts. A caller more than one whole period late is re-anchored at now: the missed
boundaries are skipped, not made up with a burst.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Pacer:
    """Period boundaries t0 + k x `period` [s] on `clock`; counts overruns and keeps each wait's lateness."""

    def __init__(self, period: float, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], object] = time.sleep) -> None:
        """`sleep` may be an event's `wait`, so that a thread paced by it can be stopped mid-period."""
        if not period > 0:
            raise ValueError(f"pacing period must be positive, got {period!r}")
        self.period = period
        self.clock = clock
        self.sleep = sleep
        self.ticks = 0
        self.overruns = 0
        self.t0 = clock()

    def start(self, ticks_done: int = 0) -> None:
        """Anchor the schedule so that boundary `ticks_done` is now (time spent before does not count)."""
        self.ticks = ticks_done
        self.t0 = self.clock() - ticks_done * self.period

    def wait(self) -> float:
        """Sleep to the next boundary; how late [s] it returned (0 when on time). A boundary already
        passed is an overrun; one passed by more than a period re-anchors the schedule."""
        self.ticks += 1
        deadline = self.t0 + self.ticks * self.period
        now = self.clock()
        if now > deadline:
            self.overruns += 1
            if now > deadline + self.period:
                self.t0 += now - deadline
        else:
            self.sleep(deadline - now)
        return max(0.0, self.clock() - deadline)
