"""Benchmark: `hil campaign` throughput, runs per hour with 1 and 2 worker processes.

The same campaign - `seeds` seeds of a scenario (default: the default one, 8 objects; `objects`
cuts it to its first N, as `hil faults` does) on the built-in emulated pulse-card bench, lockstep,
recording on - into a fresh temporary directory once per worker count. Each figure is the runs over
the wall time of the whole `run_campaign` call (worker start and imports, table, plot) x 3600; with
it how many runs succeeded, the median wall time of one run inside its worker, and the start-up a
fresh interpreter pays to import the bench (what a process per run would add to every run, and
why the campaign keeps its workers).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from hil.run.builtin_files import DEFAULT_SCENARIO_FILE
from hil.run.config_files import builtin_config
from hil.tools.campaign import CampaignSpec, run_campaign


def import_overhead_s(repeats: int = 3) -> float:
    """Median wall time [s] of a fresh interpreter importing the bench (`hil.tools.campaign_bench`)."""
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import hil.tools.campaign_bench"], env=env, check=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def throughput(workers: Sequence[int] | int = (1, 2), seeds: int = 4, scenario: Path | None = None,
               objects: int | None = None) -> dict[str, float]:
    """Runs per hour of a `seeds`-seed campaign for each worker count (see the module docstring)."""
    from hil.tools.fault_campaign import scenario_text

    counts = [workers] if isinstance(workers, int) else list(workers)
    figures: dict[str, float] = {"seeds": float(seeds), "cpus": float(os.cpu_count() or 1)}
    with tempfile.TemporaryDirectory(prefix="hil-bench-campaign-") as tmp:
        path = Path(scenario) if scenario is not None else builtin_config(DEFAULT_SCENARIO_FILE)
        if objects is not None:
            path = Path(tmp) / f"first_{objects}.toml"
            path.write_text(scenario_text(objects))
        figures["objects"] = float(objects if objects is not None else -1)
        spec = CampaignSpec(scenario=path, seeds=tuple(range(seeds)))
        for n in counts:
            start = time.perf_counter()
            result = run_campaign(spec, Path(tmp) / f"workers-{n}", workers=n)
            wall = time.perf_counter() - start
            figures[f"runs_per_hour_{n}_workers"] = len(result.rows) / wall * 3600.0
            figures[f"campaign_wall_s_{n}_workers"] = wall
            figures[f"runs_ok_{n}_workers"] = float(result.aggregate.counts["ok"])
            figures[f"run_wall_s_median_{n}_workers"] = statistics.median(r.wall_time_s for r in result.rows)
    if len(counts) > 1 and figures[f"runs_per_hour_{counts[0]}_workers"] > 0:
        figures[f"speedup_{counts[-1]}_vs_{counts[0]}_workers"] = (
            figures[f"runs_per_hour_{counts[-1]}_workers"] / figures[f"runs_per_hour_{counts[0]}_workers"])
    figures["fresh_import_s"] = import_overhead_s()
    return figures


if __name__ == "__main__":
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    objects = int(sys.argv[2]) if len(sys.argv) > 2 else None
    for key, value in throughput((1, 2), seeds, objects=objects).items():
        print(f"{key:32s} {value:10.2f}")
