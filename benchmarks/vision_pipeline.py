"""Benchmark: the per-frame vision pipeline on one core at 640x480 (median ms per frame, and fps).

`segment_ms`: HSV colour masks + morphology (`segment`, image-sized masks); `detect_ms`: the
whole detector (segmentation, blobs, features, SVM, cube top faces); `detect_orient_ms`: the
same with Tsai's projection orientation (`projection_orientation`) on each cube and square hole,
i.e. the full-frame `ShapeDetector` the bench uses (`pipeline_fps` = 1000 / detect_orient_ms);
`tracked_detect_orient_ms`: one tracked object's detection (segment, classify, orient) in a
region of interest around it (`TrackedDetector`), on gripper-camera sequences that close in on
an object a few pixels per frame (the first frame of each, which finds the object in the whole
frame, is not timed), `tracked_fps` = 1000 / that, and `tracked_roi_share` the share of timed
frames the window served (the rest searched the whole frame); `sfra_ms` / `svm_fra_ms`: Pan's
recognisers on his targets. Frames are rendered beforehand and the classifiers trained on a few
rendered scenes; neither is timed. cv2.setNumThreads(1).
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

from control.vision.classifier import ShapeClassifier
from control.vision.pipeline import ShapeDetector, projection_orientation
from control.vision.segmentation import segment
from control.vision.sfra import sfra, svm_fra
from control.vision.tracking import TrackedDetector
from hil.tools.shape_dataset import generate, random_render_params, random_view
from sim_backends.workcell import pan_workcell, random_workcell
from sim_backends.workcell.layout import SceneObject
from sim_backends.workcell.render import overhead_camera_pose, render

#: frames per tracked sequence (the first primes the track and is not timed)
SEQUENCE_FRAMES = 10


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


def _yawed(pose: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    out = pose.copy()
    out[:3, :3] = pose[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return out


def tracked_sequences(count: int, seed: int) -> list[tuple[SceneObject, list[np.ndarray]]]:
    """`count` gripper-camera sequences of SEQUENCE_FRAMES frames, each closing in on one object of a random cell:
    the camera 0.25-0.45 m above its top, starting up to 4 cm off it, steps of 1.5-3 mm (2-7 px) and 0.5 deg."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        cell = random_workcell(seed + i)
        obj = cell.objects[int(rng.integers(len(cell.objects)))]
        height = obj.position[2] + obj.size + float(rng.uniform(0.25, 0.45))
        start = np.array(obj.position[:2]) + rng.uniform(-0.04, 0.04, 2)
        step = -(start - np.array(obj.position[:2]))
        step *= float(rng.uniform(0.0015, 0.003)) / max(float(np.hypot(*step)), 1e-9)
        yaw = float(rng.uniform(-math.pi, math.pi))
        params = random_render_params(rng)
        frames = []
        for k in range(SEQUENCE_FRAMES):
            xy = start + k * step
            pose = _yawed(overhead_camera_pose(height, (float(xy[0]), float(xy[1]))), yaw + math.radians(0.5) * k)
            frames.append(render(cell, pose, params=params, rng=rng))
        out.append((obj, frames))
    return out


def _median_ms(step: Callable[[np.ndarray], object], frames: list[np.ndarray], repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in frames:
            step(frame)
        runs.append((time.perf_counter() - start) / len(frames) * 1e3)
    return statistics.median(runs)


def _tracked_ms(tracker: TrackedDetector, sequences: list[tuple[SceneObject, list[np.ndarray]]],
                repeats: int) -> tuple[float, float]:
    """Median ms per timed frame of the tracked detection, and the share of those frames the window served."""
    runs, served, timed = [], 0, 0
    for _ in range(repeats):
        elapsed = 0.0
        for obj, frames in sequences:
            tracker.reset()
            tracker.detect(frames[0], obj.colour, obj.kind)
            for frame in frames[1:]:
                start = time.perf_counter()
                tracker.detect(frame, obj.colour, obj.kind)
                elapsed += time.perf_counter() - start
                served += tracker.last_search == "roi"
                timed += 1
        runs.append(elapsed / sum(len(f) - 1 for _o, f in sequences) * 1e3)
    return statistics.median(runs), served / max(timed, 1)


def run(repeats: int = 5, frames: int = 100) -> dict[str, float]:
    """Median ms per 640x480 frame of each stage, and the detectors' frames per second."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        tsai_data = generate(0, 8, "tsai")
        tsai = ShapeClassifier("tsai").fit(tsai_data.features, tsai_data.labels)
        pan_data = generate(0, 12, "pan")
        pan = ShapeClassifier("pan").fit(pan_data.features, pan_data.labels)
        tsai_frames = _frames("tsai", frames, 100)
        pan_frames = _frames("pan", frames, 200)
        sequences = tracked_sequences(max(frames // SEQUENCE_FRAMES, 2), 300)
        oriented = ShapeDetector(tsai, orientation=projection_orientation)
        figures = {
            "segment_ms": _median_ms(segment, tsai_frames, repeats),
            "detect_ms": _median_ms(ShapeDetector(tsai), tsai_frames, repeats),
            "detect_orient_ms": _median_ms(oriented, tsai_frames, repeats),
        }
        tracked_ms, share = _tracked_ms(TrackedDetector(oriented), sequences, repeats)
        figures["tracked_detect_orient_ms"] = tracked_ms
        figures["sfra_ms"] = _median_ms(lambda f: sfra(f, pan), pan_frames, repeats)
        figures["svm_fra_ms"] = _median_ms(lambda f: svm_fra(f, pan), pan_frames, repeats)
        figures["pipeline_fps"] = 1e3 / figures["detect_orient_ms"]
        figures["tracked_fps"] = 1e3 / tracked_ms
        figures["tracked_roi_share"] = share
        return figures
    finally:
        cv2.setNumThreads(threads)


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<26} {value:10.2f}")
