"""Late periods: a per-period exchange that did not complete within its period, counted and budgeted.

A link that loses or damages one frame in fifty must cost a retry, not the run. When a driver's
per-period exchange (a MOVE round trip, a Sync Read, a SYNC and its TPDOs) cannot be completed
within the period, the driver keeps the last measurement and calls `late(why)`: the period is
counted, a line is queued for the run's /events (`take_events`), and only more than `budget` late
periods IN A ROW make it a `DeviceTimeout` naming the cause. One exchange completed in time
(`on_time`) ends the streak. Retries inside a period are counted by the driver (`retry`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from drivers.errors import DeviceTimeout

DEFAULT_LATE_BUDGET = 25
"""Late periods in a row a driver whose per-period exchange is bounded by the period tolerates by default
before a DeviceTimeout: 0.5 s at 50 Hz, as long as the devices' own watchdogs wait for a silent host
(the pulse card's `watchdog`, the CAN drives' host heartbeat timeout): the host does not give up on a
device sooner than the device gives up on the host. A device that falls silent is named within that;
one that answers late (`answered`) never runs the streak up. A driver whose late period itself takes
longer (every retry of a Dynamixel Sync Read spent) sets a smaller one."""


@dataclass
class LinkHealth:
    """The per-period exchange's health on one device: retries, late periods, the current streak."""

    device: str
    budget: int = DEFAULT_LATE_BUDGET
    retries: int = 0
    late_periods: int = 0
    streak: int = 0
    longest_streak: int = 0
    events: list[str] = field(default_factory=list)

    def retry(self, n: int = 1) -> None:
        """`n` requests sent again within a period (a lost or damaged reply)."""
        self.retries += n

    def late(self, why: str, streak: int | None = None) -> None:
        """This period's exchange did not complete (`why`, one line); past the budget a DeviceTimeout.

        `streak`: the run of late periods that counts against the budget when the device is many (a
        bus of drives: the longest run of one drive's misses, so that one lost frame here and another
        from a different drive next period do not add up to a silent device); default, every late
        period in a row."""
        self.late_periods += 1
        self.streak = self.streak + 1 if streak is None else streak
        self.longest_streak = max(self.longest_streak, self.streak)
        if self.streak > self.budget:
            raise DeviceTimeout(self.device, f"{why}; {self.streak} periods in a row (late budget "
                                f"{self.budget})")
        self.events.append(f"late period ({self.streak} in a row, budget {self.budget}): {why}")

    def on_time(self) -> None:
        """This period's exchange completed: the streak ends."""
        self.streak = 0

    def answered(self) -> None:
        """A late answer came (the device is there, only slow): the streak ends, the late period stays counted."""
        self.streak = 0

    def take_events(self) -> list[str]:
        """The late-period lines queued since the last call (for the run's /events)."""
        events, self.events = self.events, []
        return events

    def stats(self) -> dict[str, int]:
        """retries, late_periods and longest_late_streak (the run summary's `link`)."""
        return {"retries": self.retries, "late_periods": self.late_periods, "longest_late_streak": self.longest_streak}
