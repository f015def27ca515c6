"""The shape detector a controller's vision needs: its label set's SVM model and its orientation estimator."""

from __future__ import annotations

import contextlib
from typing import TextIO

from control.controllers import Controller
from control.vision.classifier import ModelError, ShapeClassifier
from control.vision.pipeline import ShapeDetector
from hil.run.config import BenchConfig


def load_detector(bench: BenchConfig, controller: type[Controller], err: TextIO, may_train: bool) -> ShapeDetector:
    """The controller's shape model (`vision_labels`); with `may_train` (an emulated bench) a missing
    one is trained once on rendered work cells, otherwise the bench refuses (`ModelError`)."""
    from hil.tools.train_shapes import default_model_path, train_shapes

    labels = controller.vision_labels
    path = bench.model or default_model_path(labels)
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
    return ShapeDetector(model, orientation=controller.orientation)
