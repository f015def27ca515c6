"""Fingerprints of lockstep runs, to prove a refactor leaves them bit-identical.

`fingerprint` runs one short lockstep pick-and-place (a sphere and a cube) and hashes the
recorded joint trajectories (/joints/measured, /joints/commanded, /joints/target: every float64
of every period) together with the run's summary (without wall-clock figures). The fixture
tests/data/lockstep_golden.json was written by `python tests/lockstep_golden.py` on the code
before the bench was reshaped (issue 11); tests/test_lockstep_golden.py compares against it.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

GOLDEN = Path(__file__).parent / "data" / "lockstep_golden.json"
BENCH_FILES = ("pulse_card_5dof.toml", "dynamixel_5dof.toml")
SEEDS = (0,)  # one seed per bench: the guard against any change to the lockstep run, at the fewest runs
TASKS = ("red_sphere", "blue_cube")
CHANNELS = ("/joints/measured", "/joints/commanded", "/joints/target")
#: figures that follow the host (its clock, its load: a retry), not the lockstep run
_WALL_CLOCK_KEYS = ("wall_time_s", "speed_vs_real_time", "recording", "clock_stats", "link", "stage_seconds")


def fingerprint(bench_file: str, seed: int, workdir: Path) -> dict[str, Any]:
    """Run `TASKS` on the built-in `bench_file` in lockstep with `seed`; digests and summary."""
    from hil.run import run_bench
    from hil.run.config import load_bench, load_scenario
    from hil.run.config_files import builtin_config
    from recordings import read_recording

    scenario = workdir / f"golden_{seed}.toml"
    scenario.write_text(f"[scenario]\ntasks = {json.dumps(list(TASKS))}\nseed = {seed}\n")
    out = workdir / f"golden_{Path(bench_file).stem}_{seed}.mcap"
    result = run_bench(load_bench(builtin_config(bench_file)), load_scenario(scenario), out)
    rec = read_recording(out)
    digests = {}
    for channel in CHANNELS:
        h = hashlib.sha256()
        for m in rec.messages[channel]:
            h.update(np.asarray(m.message.position, dtype=np.float64).tobytes())
            h.update(np.asarray(m.message.velocity, dtype=np.float64).tobytes())
        digests[channel] = h.hexdigest()
    summary = {k: v for k, v in result.summary().items() if k not in _WALL_CLOCK_KEYS}
    final = [float(x) for x in rec.messages["/joints/measured"][-1].message.position]
    return {"summary": summary, "digests": digests, "final_measured": final}


def main() -> int:
    """Write the fixture from the code as it is now."""
    golden: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for bench_file in BENCH_FILES:
            for seed in SEEDS:
                golden[f"{bench_file}/{seed}"] = fingerprint(bench_file, seed, Path(tmp))
                print(bench_file, seed, golden[f"{bench_file}/{seed}"]["summary"]["periods"], file=sys.stderr)
    GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
