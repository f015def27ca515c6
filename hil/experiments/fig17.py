"""Pan et al. 2018, Fig. 17: generalisation from 8 training lines to new start points, FCMAC-T-S vs CMAC.

Section V.E: eight start points in a plane around the goal; IBVS with K = 0.8 servos along each
line and its (feature error -> joint variation) pairs train both the FCMAC-T-S and the classical
CMAC; then both servo from three random points adjacent to the training lines. Pan: the FCMAC-T-S
converges, the CMAC ends further from the goal.

Here: the built-in Pan scenario (`hil/configs/pan_servo.toml` on `can_ra605.toml`) with IBVS
from its 8 training starts, `hil train fcmac` and `hil train cmac` on those recordings, then each
learned controller from the scenario's "near_training" starts (seeded).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TextIO

from hil.experiments import Claim, ExperimentResult, finish
from hil.experiments.servo_runs import mean_curve, servo_run, train

NAME = "fig17"
TITLE = "Fig. 17: FCMAC-T-S vs CMAC from 3 new starts near the 8 IBVS training lines (K = 0.8)"
GAIN = 0.8
NEW_STARTS = 3
#: the final mean feature error the FCMAC-T-S must reach from the new starts [px]
FCMAC_BOUND_PX = 2.0
MAX_STEPS = 600
QUICK_MAX_STEPS = 400


def run(out_dir: Path, *, quick: bool = False, seed: int = 0, progress: TextIO | None = None) -> ExperimentResult:
    """Train on 8 IBVS lines, servo both learned controllers from the new starts, compare."""
    training = out_dir / "fig17_ibvs_training.mcap"
    servo_run(training, "ibvs", {"gain": GAIN}, seed=seed, progress=progress)
    return compare(training, out_dir, steps=QUICK_MAX_STEPS if quick else MAX_STEPS, seed=seed, progress=progress)


def compare(training: Path, out_dir: Path, *, steps: int = MAX_STEPS, seed: int = 0,
            progress: TextIO | None = None) -> ExperimentResult:
    """Both models trained on the `training` recording (IBVS along the lines), each servoing from the
    new starts for at most `steps` steps; the table, claims and plot."""
    from recordings import read_recording

    start = time.perf_counter()
    pairs = len(read_recording(training).messages.get("/controller/joint_step", []))
    models = {kind: train(kind, [training], out_dir / f"fig17_{kind}.model", seed=seed) for kind in ("fcmac", "cmac")}
    runs = {name: servo_run(out_dir / f"fig17_{name}.mcap", name, {"model": str(models[kind])},
                            starts="near_training", count=NEW_STARTS, max_steps=steps, seed=seed, progress=progress)
            for name, kind in (("fcmac_ts", "fcmac"), ("cmac", "cmac"))}
    final = {name: max(s.final_error_px for s in r.servos) if r.servos else float("inf") for name, r in runs.items()}
    rows = [f"{TITLE} (seed {seed})",
            f"training: {training.name}, {pairs} (feature error, joint step) pairs",
            f"{'controller':10s} {'start':12s} {'initial [px]':>12s} {'final [px]':>10s} {'steps':>6s}  converged"]
    for name, r in runs.items():
        for s in r.servos:
            rows.append(f"{name:10s} {s.start:12s} {s.initial_error_px:12.2f} {s.final_error_px:10.3f} "
                        f"{s.steps:6d}  {'yes' if s.converged else 'no'}")
    rows.append(f"({time.perf_counter() - start:.0f} s)")
    figures = {"fcmac_ts_final_error_px": final["fcmac_ts"], "cmac_final_error_px": final["cmac"],
               "training_pairs": float(pairs)}
    claims = (
        Claim(f"FCMAC-T-S converges from {NEW_STARTS} new starts to under {FCMAC_BOUND_PX:g} px",
              final["fcmac_ts"] < FCMAC_BOUND_PX),
        Claim("the CMAC ends with a larger error than the FCMAC-T-S on the same starts",
              final["cmac"] > final["fcmac_ts"]),
    )
    curves = {name: mean_curve(r, steps) for name, r in runs.items()}

    def draw() -> Path:
        from hil.experiments.plotting import line_plot

        return line_plot(out_dir / "fig17.png", list(range(steps)), {"FCMAC-T-S": curves["fcmac_ts"],
                                                                     "CMAC": curves["cmac"]},
                         title="Fig. 17: new starts near the training lines", xlabel="step",
                         ylabel="mean feature error [px]", logy=True)

    return finish(NAME, TITLE, "\n".join(rows), figures, claims, draw)
