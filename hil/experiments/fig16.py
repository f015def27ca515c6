"""Pan et al. 2018, Fig. 16: the feature error over servo steps for gains K = 0.4, 0.8, 1.2, FCMAC-T-S vs CMAC.

Section V.D: both controllers are trained on IBVS runs made with each servo gain K; the average
feature error of the FCMAC-T-S converges to 0 faster than the CMAC's, and as K grows the CMAC's
convergence and stability get worse.

Here, for each K: IBVS with gain K along the training lines of the built-in Pan scenario, both
models trained on those recordings, then each learned controller from the same training starts
(how well each learned what IBVS did; generalisation to new starts is Fig. 17's). "Falls faster"
is measured where the curves of Fig. 16 part: the average feature error at the end of the step
budget (the mean over its last tenth), the smaller, the faster. (Over the whole window the two are
closer: the CMAC's piecewise-constant output moves the camera at a constant speed from far away,
the FCMAC-T-S slows down exponentially as IBVS does; near the goal the CMAC's output does not go
to zero and its error stalls.)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TextIO

import numpy as np

from hil.experiments import Claim, ExperimentResult, finish
from hil.experiments.servo_runs import mean_curve, servo_run, train

NAME = "fig16"
TITLE = "Fig. 16: average feature error over steps, FCMAC-T-S vs CMAC, for K = 0.4, 0.8, 1.2"
GAINS = (0.4, 0.8, 1.2)
#: (training lines, steps per run at K = 1; a run at gain K gets steps / K): full and quick. IBVS's
#: error falls as exp(-K t), so each gain gets the same share of its convergence.
FULL = (8, 240)
QUICK = (1, 120)


def run(out_dir: Path, *, quick: bool = False, seed: int = 0, progress: TextIO | None = None) -> ExperimentResult:
    """For each gain: IBVS lines, both models trained, both servo; the curves and their means."""
    start = time.perf_counter()
    lines, unit_steps = QUICK if quick else FULL
    curves: dict[str, list[float]] = {}
    figures: dict[str, float] = {}
    claims = []
    rows = [f"{TITLE} (seed {seed}; {lines} training lines, {unit_steps} / K steps)",
            f"{'K':>4s} {'controller':10s} {'mean error [px]':>16s} {'end of window [px]':>19s}"]
    for gain in GAINS:
        steps = round(unit_steps / gain)
        tag = f"k{gain:g}".replace(".", "")
        training = out_dir / f"fig16_{tag}_ibvs.mcap"
        servo_run(training, "ibvs", {"gain": gain}, lines=lines, max_steps=steps, seed=seed, progress=progress)
        end = {}
        for name, kind in (("fcmac_ts", "fcmac"), ("cmac", "cmac")):
            model = train(kind, [training], out_dir / f"fig16_{tag}_{kind}.model", seed=seed)
            result = servo_run(out_dir / f"fig16_{tag}_{name}.mcap", name, {"model": str(model)},
                               lines=lines, max_steps=steps, seed=seed, progress=progress)
            curve = mean_curve(result, steps)
            curves[f"{name} K={gain:g}"] = curve
            end[name] = float(np.mean(curve[-max(1, steps // 10):]))
            figures[f"{name}_k{gain:g}_mean_error_px"] = float(np.mean(curve))
            figures[f"{name}_k{gain:g}_end_error_px"] = end[name]
            rows.append(f"{gain:4.1f} {name:10s} {float(np.mean(curve)):16.3f} {end[name]:19.3f}")
        claims.append(Claim(f"K = {gain:g}: the FCMAC-T-S average error falls faster than the CMAC's "
                            f"(lower after {steps} steps)", end["fcmac_ts"] < end["cmac"]))
    rows.append(f"({time.perf_counter() - start:.0f} s)")

    def draw() -> Path:
        from hil.experiments.plotting import line_plot

        longest = max(len(c) for c in curves.values())
        padded = {name: c + [c[-1]] * (longest - len(c)) for name, c in curves.items()}
        return line_plot(out_dir / "fig16.png", list(range(longest)), padded, title="Fig. 16: K = 0.4 / 0.8 / 1.2",
                         xlabel="step", ylabel="average feature error [px]", logy=True)

    return finish(NAME, TITLE, "\n".join(rows), figures, tuple(claims), draw)
