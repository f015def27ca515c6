"""Servo runs of Pan's scenario for the experiments: IBVS training lines, the learned models, their runs.

Every run is `hil run hil/configs/pan_servo.toml --bench hil/configs/can_ra605.toml` with some
keys changed (`servo_run`): the RA605 on the emulated CAN drives in lockstep, each recording
kept in the experiment's folder so a figure can be checked against its data (`hil replay`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from hil.run.result import RunResult

SCENARIO = "pan_servo.toml"
BENCH = "can_ra605.toml"


def servo_run(out: Path, controller: str, options: dict[str, Any], *, starts: Any = "training", lines: int = 8,
              count: int = 3, max_steps: int = 600, seed: int = 0, progress: TextIO | None = None) -> RunResult:
    """One lockstep servo run of the built-in Pan scenario with `controller` and its [controller]
    `options`, from `starts` ("training": the first of `lines` lines; "near_training": `count` new
    starts near them; or a pose list)."""
    from control.controllers import controller_class
    from hil.run.assembly import run_bench
    from hil.run.config import load_bench, load_scenario
    from hil.run.config_files import builtin_config

    base = load_scenario(builtin_config(SCENARIO))
    servo = base.servo.model_copy(update={"starts": starts, "lines": lines, "count": count, "max_steps": max_steps})
    scenario = dataclasses.replace(base, controller=controller, servo=servo, seed=seed,
                                   controller_options=controller_class(controller).parse_options(options))
    if progress is not None:
        what = {"training": f"{lines} training lines", "near_training": f"{count} new starts near {lines} lines"}
        origin = what.get(starts, "") if isinstance(starts, str) else "the given starts"
        print(f"  {out.stem}: {controller} from {origin}", file=progress, flush=True)
    return run_bench(load_bench(builtin_config(BENCH)), scenario, out, realtime=False)


def train(kind: str, recordings: Sequence[Path], out: Path, *, epochs: int = 40, seed: int = 0) -> Path:
    """A `kind` ("fcmac" or "cmac") model trained on the recordings, written to `out`."""
    from hil.tools.train_servo import train_servo_model

    train_servo_model(kind, recordings, out, epochs=epochs, seed=seed)
    return out


def mean_curve(result: RunResult, steps: int) -> list[float]:
    """The mean over the run's starts of the feature error [px] at each step 0..steps-1 (a start that
    ended earlier holds its last error)."""
    curves = []
    for s in result.servos:
        e = s.errors_px or [math.nan]
        curves.append([e[min(k, len(e) - 1)] for k in range(steps)])
    return [float(v) for v in np.mean(np.array(curves), axis=0)] if curves else [math.nan] * steps
