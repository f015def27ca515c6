"""The result of one run and its summary JSON (a contract outside tooling reads)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Fault:
    """A fault that ended (or marked) the run."""

    device: str
    cause: str
    period: int


@dataclass
class ServoOutcome:
    """One start of a servo job: whether the mean feature error fell under the tolerance, in how many
    steps, and the error [px] at every step (the curves of Pan's Figs. 16-17; not in the summary)."""

    start: str
    converged: bool
    initial_error_px: float
    final_error_px: float
    steps: int
    reason: str
    errors_px: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """The start's entry of the summary JSON."""
        return {"start": self.start, "converged": self.converged, "initial_error_px": round(self.initial_error_px, 4),
                "final_error_px": round(self.final_error_px, 4), "steps": self.steps, "reason": self.reason}


def _percentile_ms(samples: list[float], q: float) -> float:
    return round(float(np.percentile(samples, q)) * 1e3, 6) if samples else 0.0


@dataclass
class RunResult:
    """The summary of one run (its JSON form is a contract: see `summary`)."""

    objects_total: int
    placements: list[dict[str, Any]] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)
    periods: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    recording: str = ""
    controller: str = "hardware_aware"
    seed: int = 0
    clock: str = "lockstep"
    object_states: dict[str, str] = field(default_factory=dict)
    clock_stats: dict[str, float] = field(default_factory=dict)
    min_placed: int = -1
    job: str = "pick_place"
    servos: list[ServoOutcome] = field(default_factory=list)
    starts_total: int = 0
    step_times_s: list[float] = field(default_factory=list)
    link: dict[str, int] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        """A servo job: every start converged."""
        return len(self.servos) == self.starts_total and all(s.converged for s in self.servos)

    @property
    def objects_placed(self) -> int:
        """Objects released into their own hole."""
        return sum(1 for p in self.placements if p["correct"])

    @property
    def success(self) -> bool:
        """No fault and at least `min_placed` (default: every task) objects placed correctly; for a servo
        job, no fault and every start converged."""
        if self.job == "servo":
            return not self.faults and self.converged
        need = self.objects_total if self.min_placed < 0 else self.min_placed
        return not self.faults and self.objects_placed >= need

    def summary(self) -> dict[str, Any]:
        """The summary JSON (keys objects_total ... recording are a contract; a servo job's keys are
        sim_time_s, wall_time_s, periods, faults, recording, success, final_error_px, converged, steps
        and step_time_ms {median, p99}; both: clock_stats on the wall clock, and link {retries,
        late_periods, longest_late_streak}: the driver's per-period exchange, drivers/link_health.py; and
        stage_seconds {render, vision, driver, control, plant, recording, other}: where the wall time went,
        hil/run/stage_times.py)."""
        common = {"sim_time_s": round(self.sim_time_s, 6), "wall_time_s": round(self.wall_time_s, 3),
                  "periods": self.periods,
                  "faults": [{"device": f.device, "cause": f.cause, "period": f.period} for f in self.faults],
                  "recording": self.recording, "success": self.success, "controller": self.controller,
                  "seed": self.seed, "clock": self.clock,
                  "speed_vs_real_time": round(self.sim_time_s / self.wall_time_s, 2) if self.wall_time_s > 0 else 0.0}
        job = self._servo_summary() if self.job == "servo" else {
            "objects_total": self.objects_total, "objects_placed": self.objects_placed, "placements": self.placements,
            "object_states": self.object_states}
        return {**job, **common, **({"clock_stats": self.clock_stats} if self.clock_stats else {}),
                **({"link": self.link} if self.link else {}),
                **({"stage_seconds": self.stage_seconds} if self.stage_seconds else {})}

    def _servo_summary(self) -> dict[str, Any]:
        """A servo job's own keys."""
        final = max((s.final_error_px for s in self.servos), default=float("nan"))
        return {"job": "servo",
                "final_error_px": round(final, 6) if final == final else None,
                "converged": self.converged, "steps": sum(s.steps for s in self.servos),
                "step_time_ms": {"median": _percentile_ms(self.step_times_s, 50),
                                 "p99": _percentile_ms(self.step_times_s, 99)},
                "starts_total": self.starts_total, "starts": [s.summary() for s in self.servos]}
