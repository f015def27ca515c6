"""`hil train fcmac|cmac RUN.mcap... --out MODEL`: learn a servo controller from recorded servo runs.

Pan et al. 2018 (Sec. V.E) train the FCMAC-T-S on the (feature error -> joint variation) pairs that
IBVS produces along the training lines. A servo run records both every servo period:
`/controller/feature_error` (e_u_<target>, e_v_<target> [px] ..., mean_px) and
`/controller/joint_step` (the joint variation [rad] commanded that period, one per joint), with
the period as the message sequence; `servo_pairs` joins them by period. Every recording must have
the same feature layout and joints, or the training refuses with one line.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from control.learning import Cmac, FcmacTs, InputLayout, save_model
from recordings import RecordingError, read_recording

FEATURE_TOPIC = "/controller/feature_error"
STEP_TOPIC = "/controller/joint_step"
#: the learned input range is the recorded one widened by this factor (start points a little
#: further out still quantise inside the range)
RANGE_MARGIN = 1.25


class TrainingDataError(ValueError):
    """The recordings hold no usable servo pairs, or pairs of different layouts (one line)."""


@dataclass(frozen=True)
class ServoPairs:
    """The training set: `inputs` (n, 2N) feature errors [px], `targets` (n, M) joint steps [rad]."""

    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    inputs: np.ndarray
    targets: np.ndarray
    runs: int


def _labels(message: object) -> tuple[str, ...]:
    return tuple(str(message.layout.dim[0].label).split(","))  # type: ignore[attr-defined]


def servo_pairs(paths: Sequence[Path]) -> ServoPairs:
    """The (feature error, joint step) pairs of every recording, joined by period."""
    names_in: tuple[str, ...] | None = None
    names_out: tuple[str, ...] | None = None
    xs, ys = [], []
    for path in paths:
        try:
            rec = read_recording(path)
        except (RecordingError, OSError) as exc:
            raise TrainingDataError(f"{path}: {exc}") from None
        errors, steps = rec.messages.get(FEATURE_TOPIC, []), rec.messages.get(STEP_TOPIC, [])
        if not errors or not steps:
            raise TrainingDataError(f"{path}: no servo pairs ({FEATURE_TOPIC} and {STEP_TOPIC}); record a servo "
                                    "run, e.g. `hil run hil/configs/pan_servo.toml --bench hil/configs/can_ra605.toml`")
        run_in, run_out = _labels(errors[0].message)[:-1], _labels(steps[0].message)
        if names_in is None:
            names_in, names_out = run_in, run_out
        elif (run_in, run_out) != (names_in, names_out):
            raise TrainingDataError(f"{path}: its features ({', '.join(run_in)}) and joints ({', '.join(run_out)}) "
                                    f"differ from the first recording's ({', '.join(names_in)}; "
                                    f"{', '.join(names_out or ())})")
        by_period = {m.sequence: np.asarray(m.message.data, dtype=float)[:-1] for m in errors}
        for m in steps:
            e = by_period.get(m.sequence)
            if e is not None:
                xs.append(e)
                ys.append(np.asarray(m.message.data, dtype=float))
    assert names_in is not None and names_out is not None
    x, y = np.array(xs), np.array(ys)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise TrainingDataError("the recordings hold non-finite feature errors or joint steps")
    return ServoPairs(names_in, names_out, x, y, len(paths))


def input_layout(pairs: ServoPairs, layers: int, block_elements: int, element_width: float) -> InputLayout:
    """One symmetric pixel range for every input (the recorded largest error, widened by RANGE_MARGIN),
    cut into elements `element_width` [px] wide."""
    bound = float(np.max(np.abs(pairs.inputs))) * RANGE_MARGIN
    width = element_width
    n = len(pairs.input_names)
    return InputLayout(names=pairs.input_names, lower=(-bound,) * n, upper=(bound,) * n, element_width=width,
                       layers=layers, block_elements=block_elements)


def _bar(epoch: int, epochs: int, rms: float, out: TextIO) -> None:
    done = round(30 * epoch / epochs)
    print(f"\r[{'#' * done}{'.' * (30 - done)}] epoch {epoch}/{epochs}  training rms {rms:.3e} rad", end="",
          file=out, flush=True)


def train_servo_model(kind: str, recordings: Sequence[Path], out: Path, *, epochs: int = 40, layers: int = 8,
                      block_elements: int = 40, element_width: float = 2.0, memory: int = 4096,
                      learning_rate: float | None = None, seed: int = 0,
                      progress: TextIO | None = None) -> tuple[FcmacTs | Cmac, list[float]]:
    """Train a `kind` ("fcmac" or "cmac") model on the recordings' pairs, save it to `out`; the model
    and the training RMS per epoch."""
    pairs = servo_pairs(recordings)
    layout = input_layout(pairs, layers, block_elements, element_width)
    cls = FcmacTs if kind == "fcmac" else Cmac
    options = {} if learning_rate is None else {"learning_rate": learning_rate}
    model = cls(layout, pairs.output_names, memory=memory, seed=seed, **options)
    start = time.perf_counter()
    history = model.fit(pairs.inputs, pairs.targets, epochs=epochs, shuffle_seed=seed,
                        progress=None if progress is None else (lambda e, rms: _bar(e, epochs, rms, progress)))
    if progress is not None:
        print(file=progress)
    model.training.update({"samples": len(pairs.inputs), "recordings": [str(p) for p in recordings], "epochs": epochs,
                       "final_rms": history[-1] if history else None,
                       "train_time_s": round(time.perf_counter() - start, 3)})
    save_model(out, model)
    return model, history


def run_train(kind: str, recordings: Sequence[Path], out: Path, epochs: int, seed: int) -> int:
    """The CLI: train, print the per-epoch error (a progress bar on stderr) and where the model went."""
    if epochs < 1:
        print(f"hil train {kind}: --epochs must be at least 1, got {epochs}", file=sys.stderr)
        return 2
    try:
        model, history = train_servo_model(kind, recordings, out, epochs=epochs, seed=seed, progress=sys.stderr)
    except (TrainingDataError, ValueError, OSError) as exc:
        print(f"hil train {kind}: {exc}", file=sys.stderr)
        return 2
    for i, rms in enumerate(history, 1):
        print(f"epoch {i:3d}  training rms {rms:.4e} rad")
    print(f"hil train {kind}: {model.training['samples']} pairs from {len(recordings)} recordings -> {out}")
    return 0
