"""`hil train-shapes`: train the SVM shape classifier on rendered work cells and save the model.

The model file (format "visual-servo-hil/shape-model" v2: an .npz without pickle, see
control/vision/shape_model_file.py) goes by default to `default_model_path(label_set)`:
$XDG_CACHE_HOME/visual-servo-hil/shapes-<labels>-v2.model (~/.cache when XDG_CACHE_HOME is
unset; the version in the name keeps older files out of the way); `ShapeClassifier.load(
default_model_path(labels))` reads it back.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from control.vision.classifier import LABEL_SETS, MODEL_VERSION, ShapeClassifier
from control.vision.features import FEATURE_VERSION


def default_model_path(label_set: str = "tsai") -> Path:
    """Where `hil train-shapes` writes the model of a label set by default."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "visual-servo-hil" / f"shapes-{label_set}-v{MODEL_VERSION}.model"


def train_shapes(out: Path | None, seed: int, scenes: int, label_set: str) -> int:
    """Render `scenes` training cells (and a third as many held-out ones), train, report, save; exit code."""
    from hil.tools.shape_dataset import generate

    if label_set not in LABEL_SETS:
        print(f"hil train-shapes: unknown label set {label_set!r}; choose from {', '.join(LABEL_SETS)}",
              file=sys.stderr)
        return 2
    if scenes < 1:
        print(f"hil train-shapes: --scenes must be at least 1, got {scenes}", file=sys.stderr)
        return 2
    path = Path(out) if out is not None else default_model_path(label_set)
    start = time.perf_counter()
    train = generate(seed, scenes, label_set)
    if len(set(train.labels)) < 2:
        print(f"hil train-shapes: {scenes} scene(s) gave {len(train.labels)} sample(s) of fewer than two labels; "
              "use more --scenes", file=sys.stderr)
        return 1
    counts = ", ".join(f"{k} {v}" for k, v in train.counts().items())
    print(f"train-shapes: {label_set} labels, seed {seed}, {train.scenes} scenes ({train.views} views): "
          f"{len(train.labels)} samples ({counts}); {train.unmatched} unlabelled candidates skipped")
    model = ShapeClassifier(label_set, seed=seed).fit(train.features, train.labels)
    held_out = generate(seed + 1_000_003, max(1, scenes // 3), label_set)
    if held_out.labels:
        predicted = np.array(model.predict(held_out.features))
        accuracy = float(np.mean(predicted == np.array(held_out.labels)))
        print(f"held-out: {held_out.scenes} scenes, {len(held_out.labels)} samples, accuracy {100 * accuracy:.2f} %")
    else:
        print("held-out: no samples")
    try:
        model.save(path)
    except OSError as exc:
        print(f"hil train-shapes: cannot write {path}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"wrote {path} (shape model v{MODEL_VERSION}, features v{FEATURE_VERSION}) "
          f"in {time.perf_counter() - start:.1f} s")
    return 0
