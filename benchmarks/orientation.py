"""Benchmark: cost of one orientation estimate (Tsai et al. 2015, Section III) per method.

A 100x100-px square blob, anti-aliased, at 17 deg in a 160x160 mask; each estimate starts from
the mask (boundary extraction included). Reports medians over repeated runs, in milliseconds
per estimate.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

from control.vision.orientation import (
    estimate_orientation_minarearect,
    estimate_orientation_moments,
    estimate_orientation_projection,
)


def _square_blob(size: int = 160, side: float = 100.0, angle_deg: float = 17.0, supersample: int = 8) -> np.ndarray:
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    half = side / 2
    corners = [(c * x - s * y, s * x + c * y) for x, y in [(half, half), (-half, half), (-half, -half), (half, -half)]]
    centre = (size - 1) / 2
    pts = np.array([[centre + x, centre - y] for x, y in corners])
    big = np.zeros((size * supersample, size * supersample), np.uint8)
    cv2.fillPoly(big, [np.round(((pts + 0.5) * supersample - 0.5) * 256).astype(np.int32)], 255, cv2.LINE_8, 8)
    return cv2.resize(big, (size, size), interpolation=cv2.INTER_AREA)


def _per_call_ms(fn: Callable[[], object], count: int) -> float:
    start = time.perf_counter()
    for _ in range(count):
        fn()
    return (time.perf_counter() - start) / count * 1e3


def run(repeats: int = 5, count: int = 200) -> dict[str, float]:
    """Run the benchmark; returns median milliseconds per estimate by method."""
    mask = _square_blob()
    cases: dict[str, Callable[[], object]] = {
        "projection_ms": lambda: estimate_orientation_projection(mask),
        "moments_ms": lambda: estimate_orientation_moments(mask),
        "minarearect_ms": lambda: estimate_orientation_minarearect(mask),
    }
    results: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            results[name].append(_per_call_ms(fn, count))
    return {name: statistics.median(values) for name, values in results.items()}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:20s} {value:9.3f}")
