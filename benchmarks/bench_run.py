"""Benchmark: `hil run` itself, the full emulated pick-and-place, and the real-time loop.

Lockstep: the default scenario (8 objects into the 4 boxes, rendered cameras, detector, the bench
file's emulated arm behind its pty, recording on to a temporary directory) for seeds 0..N-1;
reports how many seeds placed all 8 objects in their own holes, the median speed as a multiple of
real time (simulated time / wall time, recording included), and where the wall time went: each stage's
share of it and its mean cost per period over all seeds (`share_<stage>`, `us_per_period_<stage>`: render,
vision, driver round trip, control, plant, recording, other; hil/run/stage_times.py).

Real time: the same bench on the wall clock at 100 Hz (period 10 ms) for `realtime_seconds`:
the job as far as it gets, ended by the scenario's period limit: the move to the ready pose (a
minimum-jerk servo through supervisor, driver, card, world, cameras and recorder), the table
calibration and task plan beside the loop, then the first objects' servoing with vision in its worker.
Reports the start lateness of each period (jitter) p50, p99 and max in ms, the number of overruns
and overruns per 1,000 periods (`hil bench bench_run` runs it for 30 s: 3,000 periods, enough to
tell 1 in 1,000).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import tempfile
from pathlib import Path

from hil.run import RunResult, run_bench
from hil.run.config import load_bench, load_scenario

REALTIME_PERIOD_S = 0.01


def run_seed(seed: int, directory: Path, bench: Path | None = None) -> RunResult:
    """The default scenario for one seed on a bench file (default: the pulse card's), lockstep, recorded
    into `directory`."""
    return run_bench(load_bench(bench), load_scenario(), directory / f"seed{seed}.mcap", seed=seed, realtime=False)


def run_realtime(seconds: float, directory: Path) -> RunResult:
    """The bench on the wall clock at 100 Hz for `seconds` (stopped by scenario.max_periods)."""
    bench = dataclasses.replace(load_bench(), period_s=REALTIME_PERIOD_S, clock="realtime")
    scenario = dataclasses.replace(load_scenario(), max_periods=max(1, round(seconds / REALTIME_PERIOD_S)))
    return run_bench(bench, scenario, directory / "realtime.mcap", realtime=True)


def _stage_figures(stages: dict[str, float], periods: int) -> dict[str, float]:
    """Each stage's share of the wall time and its mean cost per period [us]."""
    total = sum(stages.values())
    figures: dict[str, float] = {}
    for stage, seconds in stages.items():
        figures[f"share_{stage}"] = seconds / total if total > 0 else 0.0
        figures[f"us_per_period_{stage}"] = seconds / periods * 1e6 if periods else 0.0
    return figures


def run(seeds: int = 20, realtime_seconds: float = 2.0, verbose: bool = True,
        bench: Path | None = None) -> dict[str, float]:
    """Seeds that placed all 8 correctly, median speed vs real time; real-time jitter and overruns
    (`realtime_seconds` 0: no real-time part). `bench`: the bench file (default: the pulse card's).

    `verbose`: each seed that did not place all 8 is named on stderr with its states, faults and
    wrong placements, so a figure below the total can be explained.
    """
    ok = 0
    speeds: list[float] = []
    stages: dict[str, float] = {}
    periods = 0
    with tempfile.TemporaryDirectory(prefix="hil-bench-run-") as tmp:
        directory = Path(tmp)
        for seed in range(seeds):
            result = run_seed(seed, directory, bench)
            placed_right = (result.objects_total == 8 and result.objects_placed == 8
                            and all(p["correct"] for p in result.placements) and not result.faults)
            ok += placed_right
            speeds.append(result.sim_time_s / result.wall_time_s if result.wall_time_s > 0 else 0.0)
            periods += result.periods
            for stage, seconds in result.stage_seconds.items():
                stages[stage] = stages.get(stage, 0.0) + seconds
            if verbose and not placed_right:
                wrong = [p for p in result.placements if not p["correct"]]
                print(f"bench_run: seed {seed}: {result.objects_placed}/8 placed, states {result.object_states}, "
                      f"faults {result.summary()['faults']}, wrong {wrong}", file=sys.stderr)
            (directory / f"seed{seed}.mcap").unlink(missing_ok=True)
        figures = {
            "seeds_ok": float(ok),
            "seeds_total": float(seeds),
            "speed_vs_real_time_median": statistics.median(speeds) if speeds else 0.0,
            "speed_vs_real_time_min": min(speeds) if speeds else 0.0,
            **_stage_figures(stages, periods),
        }
        if realtime_seconds <= 0:
            return figures
        rt = run_realtime(realtime_seconds, directory)
        stops = [f for f in rt.faults if f.device != "bench/clock"]
        if verbose and stops:  # the period limit ends it; anything else is why its figures are short
            print(f"bench_run: real time stopped at period {rt.periods}: {stops[0].device}: {stops[0].cause}",
                  file=sys.stderr)
    stats = rt.clock_stats
    return {
        **figures,
        "realtime_hz": 1.0 / REALTIME_PERIOD_S,
        "realtime_periods": float(rt.periods),
        "jitter_p50_ms": stats.get("jitter_p50_ms", 0.0),
        "jitter_p99_ms": stats.get("jitter_p99_ms", 0.0),
        "jitter_max_ms": stats.get("jitter_max_ms", 0.0),
        "overruns": stats.get("overruns", 0.0),
        "overruns_per_1000_periods": 1000.0 * stats.get("overruns", 0.0) / rt.periods if rt.periods else 0.0,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(int(sys.argv[1]) if len(sys.argv) > 1 else 20, verbose=True), indent=2))
