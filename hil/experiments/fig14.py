"""Pan et al. 2018, Fig. 14: time per servo step, IBVS vs FCMAC-T-S (and the CMAC).

Section V.C: IBVS computes the interaction matrix's and the Jacobian's pseudo-inverses every
cycle (about 65 ms a step on Pan's PC); the FCMAC-T-S maps the feature error straight to the
joint variation (about 16 ms), four times faster.

Here: IBVS servos along the training lines of the built-in Pan scenario on the emulated RA605;
its recording trains both models; then the recorded run is replayed through the three
controllers in one process (hil/experiments/step_timing.py): the same inputs, in the same order,
each `step` timed alone with nothing else running. Absolute times are this machine's, not Pan's
(whose steps include image processing); the claim is the ratio.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TextIO

import numpy as np

from hil.experiments import Claim, ExperimentResult, finish
from hil.experiments.servo_runs import BENCH, servo_run, train

NAME = "fig14"
TITLE = "Fig. 14: time per servo step of IBVS, FCMAC-T-S and CMAC on the same starts"
PAPER_MS = {"ibvs": 65.0, "fcmac_ts": 16.0}
#: Pan's ratio IBVS / FCMAC-T-S is about 4; the claim here is at least that
RATIO_CLAIM = 4.0
LINES, QUICK_LINES = 8, 2


def run(out_dir: Path, *, quick: bool = False, seed: int = 0, progress: TextIO | None = None) -> ExperimentResult:
    """IBVS from the training starts, both models trained on it, the run replayed through all three."""
    training = out_dir / "fig14_ibvs.mcap"
    servo_run(training, "ibvs", {"gain": 0.8}, lines=QUICK_LINES if quick else LINES, seed=seed, progress=progress)
    return measure(training, out_dir, repeats=1 if quick else 3, seed=seed)


def measure(training: Path, out_dir: Path, *, repeats: int = 3, seed: int = 0) -> ExperimentResult:
    """Both models trained on the IBVS recording `training`, then the recording replayed through the
    three controllers `repeats` times; the table, the claim and the plot."""
    from hil.experiments.step_timing import recorded_episodes, time_steps
    from hil.run.config import load_bench
    from hil.run.config_files import builtin_config

    start = time.perf_counter()
    options = {"ibvs": {"gain": 0.8}}
    for name, kind in (("fcmac_ts", "fcmac"), ("cmac", "cmac")):
        options[name] = {"model": str(train(kind, [training], out_dir / f"fig14_{kind}.model", seed=seed))}
    bench = load_bench(builtin_config(BENCH))
    episodes = recorded_episodes(training, bench.period_s)
    samples = {name: time_steps(bench, name, opts, episodes, repeats=repeats) * 1e3 for name, opts in options.items()}
    times = {name: {"median": float(np.median(t)), "p99": float(np.percentile(t, 99))} for name, t in samples.items()}
    ratio = times["ibvs"]["median"] / times["fcmac_ts"]["median"]
    rows = [f"{TITLE} (seed {seed}, {len(episodes)} starts replayed, {len(samples['ibvs'])} steps each)",
            f"{'controller':10s} {'median [ms]':>12s} {'p99 [ms]':>10s} {'Pan [ms]':>9s}"]
    for name in samples:
        paper = PAPER_MS.get(name)
        rows.append(f"{name:10s} {times[name]['median']:12.4f} {times[name]['p99']:10.4f} "
                    f"{paper if paper is not None else '-':>9}")
    rows.append(f"IBVS / FCMAC-T-S: {ratio:.1f}x here, {PAPER_MS['ibvs'] / PAPER_MS['fcmac_ts']:.1f}x in the paper "
                f"({time.perf_counter() - start:.0f} s)")
    figures = {f"{name}_{k}_ms": v for name, t in times.items() for k, v in t.items()}
    figures["ibvs_over_fcmac_ts"] = ratio
    claims = (Claim(f"an FCMAC-T-S step is at least {RATIO_CLAIM:g}x faster than an IBVS step", ratio >= RATIO_CLAIM),)

    def draw() -> Path:
        from hil.experiments.plotting import line_plot

        steps = list(range(len(samples["ibvs"])))
        return line_plot(out_dir / "fig14.png", steps, {n: list(t) for n, t in samples.items()},
                         title="Fig. 14: time per servo step (same inputs)", xlabel="step", ylabel="ms", logy=True)

    return finish(NAME, TITLE, "\n".join(rows), figures, claims, draw)
