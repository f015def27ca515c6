"""Benchmark: the per-frame vision pipeline on one core at 640x480 (median ms per frame, and fps).

`segment_ms`: HSV colour masks + morphology; `detect_ms`: the whole detector (segmentation,
blobs, features, SVM, cube top faces); `detect_orient_ms`: the same with Tsai's projection
orientation (`projection_orientation`) on each cube and square hole;
`sfra_ms` / `svm_fra_ms`: Pan's recognisers on his targets. Frames are rendered beforehand and
the classifiers trained on a few rendered scenes; neither is timed. cv2.setNumThreads(1).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

from control.vision.classifier import ShapeClassifier
from control.vision.pipeline import detect, projection_orientation
from control.vision.segmentation import segment
from control.vision.sfra import sfra, svm_fra
from hil.tools.shape_dataset import generate, random_render_params, random_view
from sim_backends.workcell import pan_workcell, random_workcell
from sim_backends.workcell.render import render


def _frames(label_set: str, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(count):
        if label_set == "tsai":
            cell = random_workcell(seed + i % 7)
            pose = random_view(rng, "overhead" if i % 3 == 0 else "gripper")
        else:
            cell = pan_workcell(interference=bool(i % 2))
            pose = random_view(rng, "pan")
            pose[:2, 3] = (0.30 + rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02))
        frames.append(render(cell, pose, params=random_render_params(rng), rng=rng))
    return frames


def _median_ms(step: Callable[[np.ndarray], object], frames: list[np.ndarray], repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in frames:
            step(frame)
        runs.append((time.perf_counter() - start) / len(frames) * 1e3)
    return statistics.median(runs)


def run(repeats: int = 5, frames: int = 100) -> dict[str, float]:
    """Median ms per 640x480 frame of each stage, and the detector's frames per second."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        tsai_data = generate(0, 8, "tsai")
        tsai = ShapeClassifier("tsai").fit(tsai_data.features, tsai_data.labels)
        pan_data = generate(0, 12, "pan")
        pan = ShapeClassifier("pan").fit(pan_data.features, pan_data.labels)
        tsai_frames = _frames("tsai", frames, 100)
        pan_frames = _frames("pan", frames, 200)
        figures = {
            "segment_ms": _median_ms(segment, tsai_frames, repeats),
            "detect_ms": _median_ms(lambda f: detect(f, tsai), tsai_frames, repeats),
            "detect_orient_ms": _median_ms(lambda f: detect(f, tsai, orientation=projection_orientation),
                                           tsai_frames, repeats),
        }
        figures["sfra_ms"] = _median_ms(lambda f: sfra(f, pan), pan_frames, repeats)
        figures["svm_fra_ms"] = _median_ms(lambda f: svm_fra(f, pan), pan_frames, repeats)
        figures["pipeline_fps"] = 1e3 / figures["detect_orient_ms"]
        return figures
    finally:
        cv2.setNumThreads(threads)


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<20} {value:10.2f}")
