"""Benchmark: time per servo step of IBVS, FCMAC-T-S and CMAC on the same inputs (Pan et al., Fig. 14).

An IBVS servo run of the built-in Pan scenario (`lines` training lines on the emulated RA605,
lockstep) is recorded; both models are trained on it (`hil train`); then the recorded run is
replayed through the three controllers in this process (hil/experiments/step_timing.py), each
`Controller.step` timed alone, `repeats` times. Figures: median and p99 [us] per controller (the
medians over the repeats), and the ratio IBVS / FCMAC-T-S next to the paper's 65 / 16 ms. The
issue's targets: an IBVS step (4 points) at most 50 us for the law and the joint solve
(`servo_law`), the FCMAC-T-S step at least 5x faster than our IBVS step.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

import numpy as np

PAPER_RATIO = 65.0 / 16.0


def run(lines: int = 2, repeats: int = 5) -> dict[str, float]:
    """The figures (see the module docstring)."""
    from hil.experiments.servo_runs import BENCH, servo_run, train
    from hil.experiments.step_timing import recorded_episodes, time_steps
    from hil.run.config import load_bench
    from hil.run.config_files import builtin_config

    bench = load_bench(builtin_config(BENCH))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        recording = out / "ibvs.mcap"
        servo_run(recording, "ibvs", {"gain": 0.8}, lines=lines)
        options = {"ibvs": {"gain": 0.8},
                   "fcmac_ts": {"model": str(train("fcmac", [recording], out / "fcmac.model", epochs=10))},
                   "cmac": {"model": str(train("cmac", [recording], out / "cmac.model", epochs=10))}}
        episodes = recorded_episodes(recording, bench.period_s)
        per_repeat: dict[str, list[tuple[float, float]]] = {name: [] for name in options}
        for _ in range(repeats):
            for name, opts in options.items():
                t = time_steps(bench, name, opts, episodes, repeats=1) * 1e6
                per_repeat[name].append((float(np.median(t)), float(np.percentile(t, 99))))
    figures: dict[str, float] = {"steps": float(sum(len(e.inputs) for e in episodes))}
    for name, values in per_repeat.items():
        figures[f"{name}_median_us"] = statistics.median(v[0] for v in values)
        figures[f"{name}_p99_us"] = statistics.median(v[1] for v in values)
    figures["ibvs_over_fcmac_ts"] = figures["ibvs_median_us"] / figures["fcmac_ts_median_us"]
    figures["paper_ibvs_over_fcmac_ts"] = PAPER_RATIO
    return figures
