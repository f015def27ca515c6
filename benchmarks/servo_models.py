"""Benchmark: the servo hot path of the learnt controllers, FCMAC-T-S and its CMAC baseline.

One call is `predict` on one feature error vector: N = 8 inputs (4 points x (u, v) pixel errors),
M = 6 joint variations, the default layout (K = 8 layers, C = 16, dd = 10 px, 4096 rows per layer).
Each call is timed on its own (perf_counter_ns), over fresh inputs, after a warm-up; the figures
are the median and the 99th percentile over all calls of all repeats, in microseconds. Also the
vectorised `predict_batch` per row and one training step (`fit` per sample and epoch).
"""

from __future__ import annotations

import time

import numpy as np

from control.learning import Cmac, FcmacTs, InputLayout

FEATURES = tuple(f"e_{axis}_{shape}" for shape in ("triangle", "circle", "square", "cross") for axis in "uv")
JOINTS = tuple(f"joint_{i}" for i in range(1, 7))


def _training_set(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Feature errors in the pixel range and a smooth map to joint steps, enough to fill some rows."""
    errors = rng.uniform(-200.0, 200.0, (n, len(FEATURES)))
    gains = rng.normal(scale=5e-4, size=(len(JOINTS), len(FEATURES)))
    return errors, errors @ gains.T


def _call_us(model: FcmacTs | Cmac, inputs: np.ndarray) -> np.ndarray:
    """Microseconds of each `predict` call, one per input row."""
    predict, clock = model.predict, time.perf_counter_ns
    times = np.empty(len(inputs))
    for i, e in enumerate(inputs):
        start = clock()
        predict(e)
        times[i] = clock() - start
    return times / 1000.0


def run(count: int = 20000, repeats: int = 5) -> dict[str, float]:
    """Median and p99 us per predict of both models, us per row of predict_batch and per training step."""
    rng = np.random.default_rng(0)
    layout = InputLayout(FEATURES, -320.0, 320.0)
    errors, targets = _training_set(rng, 500)
    figures: dict[str, float] = {}
    for name, model in (("fcmac_ts", FcmacTs(layout, JOINTS)), ("cmac", Cmac(layout, JOINTS))):
        start = time.perf_counter()
        model.fit(errors, targets, epochs=4)
        figures[f"{name}_fit_us_per_step"] = (time.perf_counter() - start) / (4 * len(errors)) * 1e6
        inputs = rng.uniform(-320.0, 320.0, (count, len(FEATURES)))
        _call_us(model, inputs[: min(count, 1000)])  # warm-up
        calls = np.concatenate([_call_us(model, inputs) for _ in range(repeats)])
        figures[f"{name}_predict_median_us"] = float(np.median(calls))
        figures[f"{name}_predict_p99_us"] = float(np.percentile(calls, 99))
        start = time.perf_counter()
        model.predict_batch(inputs)
        figures[f"{name}_batch_us_per_row"] = (time.perf_counter() - start) / count * 1e6
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:28s} {value:9.2f}")
