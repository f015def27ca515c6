"""The result of one run and its summary JSON (a contract outside tooling reads)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Fault:
    """A fault that ended (or marked) the run."""

    device: str
    cause: str
    period: int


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

    @property
    def objects_placed(self) -> int:
        """Objects released into their own hole."""
        return sum(1 for p in self.placements if p["correct"])

    @property
    def success(self) -> bool:
        """No fault and at least `min_placed` (default: every task) objects placed correctly."""
        need = self.objects_total if self.min_placed < 0 else self.min_placed
        return not self.faults and self.objects_placed >= need

    def summary(self) -> dict[str, Any]:
        """The summary JSON (keys objects_total ... recording are a contract)."""
        return {"objects_total": self.objects_total, "objects_placed": self.objects_placed,
                "placements": self.placements, "sim_time_s": round(self.sim_time_s, 6),
                "wall_time_s": round(self.wall_time_s, 3), "periods": self.periods,
                "faults": [{"device": f.device, "cause": f.cause, "period": f.period} for f in self.faults],
                "recording": self.recording, "success": self.success, "controller": self.controller,
                "seed": self.seed, "clock": self.clock, "object_states": self.object_states,
                "speed_vs_real_time": round(self.sim_time_s / self.wall_time_s, 2) if self.wall_time_s > 0 else 0.0,
                **({"clock_stats": self.clock_stats} if self.clock_stats else {})}
