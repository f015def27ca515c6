"""The shape detector a controller's vision needs: its label set's SVM model and its orientation estimator."""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path
from typing import TextIO

from control.controllers import Controller
from control.vision.classifier import ModelError, ShapeClassifier
from control.vision.pipeline import ShapeDetector
from control.vision.scratch import FrameScratch
from control.vision.tracking import TrackedDetector
from hil.run.config import BenchConfig
from hil.run.vision_worker import TargetDetector


def load_detector(bench: BenchConfig, controller: type[Controller], err: TextIO, may_train: bool) -> ShapeDetector:
    """The controller's shape detector: its label set's model (`load_shape_model`) and orientation estimator."""
    model = load_shape_model(bench, controller.vision_labels, err, may_train)
    return ShapeDetector(model, orientation=controller.orientation)


def load_shape_model(bench: BenchConfig, labels: str, err: TextIO, may_train: bool,
                     path: Path | None = None) -> ShapeClassifier:
    """The SVM shape model of label set `labels` at `path` (None: the bench file's [bench.vision] model,
    else the label set's default path); with `may_train` (an emulated bench) a missing one is
    trained once on rendered work cells, otherwise the bench refuses (`ModelError`)."""
    from hil.tools.train_shapes import default_model_path, train_shapes

    path = path or bench.model or default_model_path(labels)
    try:
        model = ShapeClassifier.load(path, labels)
    except ModelError:
        if not may_train:
            raise
        print(f"hil run: no usable shape model at {path}; training one now with `hil train-shapes` "
              "(once, about a minute)", file=err)
        with contextlib.redirect_stdout(err):
            if train_shapes(path, 0, 60, labels) != 0:
                raise
        model = ShapeClassifier.load(path, labels)
    return model


def target_detector(detector: ShapeDetector, anchor: tuple[float, float] | None = None) -> TargetDetector:
    """The gripper camera's detector of one object at a time, on `detector`'s model and parameters: tracked in
    a window around where it was last seen, the whole frame when it is lost (control/vision/tracking.py,
    exactly the full frame's detections); `anchor` (the controller's reference pixel) picks the first."""
    # its own work buffers: on the wall clock it runs in the vision thread while `detector` may serve another
    return TrackedDetector(dataclasses.replace(detector, scratch=FrameScratch()), anchor=anchor)
