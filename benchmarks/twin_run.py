"""Benchmark: `hil run` on the physical code path against the emulated twin (`hil emulate bench`).

The twin runs in its own process (card on a pty, MJPEG cameras over HTTP, world on the wall
clock), as a physical bench would be outside the bench's process; `hil run` opens it through a
physical bench file. Reports, over the tasks, the objects the controller placed and those the
twin's world judged correct (the ground truth), sim time per object, and the real-time loop's
jitter (p50, p99, max in ms) and overruns at the bench period (20 ms).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from hil.run import run_bench
from hil.run.config import load_bench, load_scenario


def run(tasks: tuple[str, ...] = ("red_sphere", "green_cube")) -> dict[str, float]:
    """One real-time run of `tasks` against a fresh twin; figures as described in the module docstring."""
    with tempfile.TemporaryDirectory(prefix="hil-bench-twin-") as tmp:
        root = Path(tmp)
        bench_file, judged = root / "twin.toml", root / "placements.json"
        twin = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "bench", "--write-bench", str(bench_file),
                                 "--placements", str(judged)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            assert twin.stdout is not None
            for _ in range(4):  # device, two cameras, bench file
                twin.stdout.readline()
            scenario = root / "scenario.toml"
            scenario.write_text('[scenario]\nworkcell = "default"\ntasks = [' + ", ".join(f'"{t}"' for t in tasks)
                                + "]\n")
            result = run_bench(load_bench(bench_file), load_scenario(scenario), root / "twin.mcap")
            twin.send_signal(signal.SIGINT)
            twin.communicate(timeout=30)
        finally:
            if twin.poll() is None:
                twin.kill()
        world = json.loads(judged.read_text())["placements"]
    stats = result.clock_stats
    return {
        "objects": float(len(tasks)),
        "placed_by_controller": float(result.objects_placed),
        "correct_by_world": float(sum(p["correct"] for p in world)),
        "sim_s_per_object": result.sim_time_s / max(1, len(tasks)),
        "periods": float(result.periods),
        "jitter_p50_ms": stats.get("jitter_p50_ms", 0.0),
        "jitter_p99_ms": stats.get("jitter_p99_ms", 0.0),
        "jitter_max_ms": stats.get("jitter_max_ms", 0.0),
        "overruns": stats.get("overruns", 0.0),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
