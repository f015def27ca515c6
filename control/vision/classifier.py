"""SVM shape classifier (Tsai et al. 2015 Section II-B; Pan et al. 2018 S-FRA) and its model file.

scikit-learn's SVC is LIBSVM (opencv-python-headless has no cv2.ml): an RBF kernel on
standardised features, balanced class weights. Two label sets: "tsai" (sphere, cube,
round_hole, square_hole) and "pan" (circle, square, triangle, cross).

Model file (`save`/`load`), format "visual-servo-hil/shape-model" version 1: one line of
UTF-8 JSON header, then a pickle of the fitted sklearn Pipeline. The header holds format,
version, feature_version, feature_names, features_used, label_set, labels, sklearn version, training seed,
sample count and the SHA-256 of the pickle, so a stale or damaged file is refused before
anything is unpickled. Pickle runs code when loaded: load only files you trust (your own).
"""

from __future__ import annotations

import hashlib
import json
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import sklearn
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from control.vision.features import FEATURE_NAMES, FEATURE_VERSION, GEOMETRIC_FEATURE_NAMES

MODEL_FORMAT = "visual-servo-hil/shape-model"
MODEL_VERSION = 1
LABEL_SETS: dict[str, tuple[str, ...]] = {
    "tsai": ("sphere", "cube", "round_hole", "square_hole"),
    "pan": ("circle", "square", "triangle", "cross"),
}
#: the features each label set's SVM sees: Tsai's needs appearance (hole vs solid); Pan's
#: shapes each have one colour, so its SVM sees geometry only and colour stays with eq. 12
LABEL_SET_FEATURES: dict[str, tuple[str, ...]] = {"tsai": FEATURE_NAMES, "pan": GEOMETRIC_FEATURE_NAMES}
_RETRAIN = "retrain with `hil train-shapes`"


class ModelError(Exception):
    """A shape model file that is missing, stale or corrupted; the message is one line."""


class ShapeClassifier:
    """StandardScaler + RBF SVC for one label set.

    `fit` and `predict` take full `FEATURE_NAMES` vectors; the SVM sees the label set's
    `LABEL_SET_FEATURES` columns (`self.features`).
    """

    def __init__(self, label_set: str = "tsai", c: float = 10.0, gamma: float | str = "scale", seed: int = 0) -> None:
        if label_set not in LABEL_SETS:
            raise ValueError(f"unknown label set {label_set!r}; choose from {', '.join(LABEL_SETS)}")
        self.label_set = label_set
        self.labels = LABEL_SETS[label_set]
        self.features = LABEL_SET_FEATURES[label_set]
        self._columns = [FEATURE_NAMES.index(n) for n in self.features]
        self.seed = seed
        self.samples = 0
        self.pipeline = Pipeline([
            ("scale", StandardScaler()),
            # probability stays at its default False: passing it warns (deprecated in sklearn 1.9)
            ("svm", SVC(kernel="rbf", C=c, gamma=gamma, class_weight="balanced", random_state=seed)),
        ])
        self._fitted = False

    def fit(self, features: np.ndarray, labels: Sequence[str]) -> ShapeClassifier:
        """Train on an (n, len(FEATURE_NAMES)) array and n labels from this label set."""
        x = np.asarray(features, dtype=float)
        if x.ndim != 2 or x.shape[1] != len(FEATURE_NAMES):
            raise ValueError(f"features must be (n, {len(FEATURE_NAMES)}), got {x.shape}")
        unknown = sorted(set(labels) - set(self.labels))
        if unknown:
            raise ValueError(f"labels {unknown} are not in label set {self.label_set!r}")
        self.pipeline.fit(x[:, self._columns], list(labels))
        self.samples = len(x)
        self._fitted = True
        return self

    def _inputs(self, features: np.ndarray) -> np.ndarray | None:
        """The SVM's columns of an (n, len(FEATURE_NAMES)) array; None for n = 0."""
        if not self._fitted:
            raise ValueError("untrained shape classifier: fit it, or load a model written by `hil train-shapes`")
        x = np.atleast_2d(np.asarray(features, dtype=float))
        if x.size == 0:
            return None
        if x.ndim != 2 or x.shape[1] != len(FEATURE_NAMES):
            raise ValueError(f"features must be (n, {len(FEATURE_NAMES)}), got {x.shape}")
        return x[:, self._columns]

    def predict(self, features: np.ndarray) -> list[str]:
        """Labels of an (n, len(FEATURE_NAMES)) array (an empty list for n = 0)."""
        x = self._inputs(features)
        return [] if x is None else [str(v) for v in self.pipeline.predict(x)]

    def predict_scored(self, features: np.ndarray) -> list[tuple[str, float]]:
        """(label, score) per row; the score is the winning class's one-vs-rest decision value."""
        x = self._inputs(features)
        if x is None:
            return []
        scores = np.atleast_2d(self.pipeline.decision_function(x))
        classes = self.pipeline.classes_
        if scores.shape[1] == 1:  # two classes: sklearn returns one column
            scores = np.hstack([-scores, scores])
        best = scores.argmax(axis=1)
        return [(str(classes[i]), float(scores[r, i])) for r, i in enumerate(best)]

    def header(self) -> dict[str, Any]:
        """The model file's header (without the payload hash)."""
        return {"format": MODEL_FORMAT, "version": MODEL_VERSION, "feature_version": FEATURE_VERSION,
                "feature_names": list(FEATURE_NAMES),
                "features_used": list(self.features), "label_set": self.label_set, "labels": list(self.labels),
                "sklearn": sklearn.__version__, "seed": self.seed, "samples": self.samples}

    def save(self, path: Path) -> None:
        """Write the versioned model file to `path` (parent directories are created)."""
        if not self._fitted:
            raise ValueError("cannot save an untrained shape classifier")
        payload = pickle.dumps(self.pipeline, protocol=pickle.HIGHEST_PROTOCOL)
        header = {**self.header(), "payload_sha256": hashlib.sha256(payload).hexdigest()}
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(json.dumps(header).encode() + b"\n" + payload)
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path, label_set: str | None = None) -> ShapeClassifier:
        """Read a model written by `save`; raises ModelError if missing, stale or corrupted.

        Only load trusted files: the payload is a pickle. `label_set`, if given, must match.
        """
        path = Path(path)
        try:
            blob = path.read_bytes()
        except FileNotFoundError:
            raise ModelError(f"no shape model at {path}: run `hil train-shapes`") from None
        except OSError as exc:
            raise ModelError(f"cannot read shape model {path}: {exc.strerror}") from None
        head, sep, payload = blob.partition(b"\n")
        try:
            header = json.loads(head.decode())
            if not sep or not isinstance(header, dict):
                raise ValueError
        except ValueError:
            raise ModelError(f"shape model {path} is corrupted (no valid header); {_RETRAIN}") from None
        if header.get("format") != MODEL_FORMAT:
            raise ModelError(f"{path} is not a shape model (format {header.get('format')!r}); {_RETRAIN}")
        if header.get("version") != MODEL_VERSION:
            raise ModelError(f"shape model {path} has file version {header.get('version')}, this bench reads "
                             f"version {MODEL_VERSION}; {_RETRAIN}")
        if header.get("feature_version") != FEATURE_VERSION or header.get("feature_names") != list(FEATURE_NAMES):
            raise ModelError(f"shape model {path} was trained for features v{header.get('feature_version')}, "
                             f"this bench computes features v{FEATURE_VERSION}; {_RETRAIN}")
        stored_set = header.get("label_set")
        if stored_set not in LABEL_SETS or header.get("labels") != list(LABEL_SETS[stored_set]):
            raise ModelError(f"shape model {path} has an unknown label set {stored_set!r}; {_RETRAIN}")
        if header.get("features_used") != list(LABEL_SET_FEATURES[stored_set]):
            raise ModelError(f"shape model {path} was trained on other features than features v{FEATURE_VERSION} "
                             f"uses for {stored_set!r}; {_RETRAIN}")
        if header.get("sklearn") != sklearn.__version__:
            raise ModelError(f"shape model {path} was trained with scikit-learn {header.get('sklearn')}, "
                             f"this bench has {sklearn.__version__}; {_RETRAIN}")
        if label_set is not None and stored_set != label_set:
            raise ModelError(f"shape model {path} classifies the {stored_set!r} labels, not {label_set!r}; "
                             f"{_RETRAIN} --labels {label_set}")
        if hashlib.sha256(payload).hexdigest() != header.get("payload_sha256"):
            raise ModelError(f"shape model {path} is corrupted (checksum mismatch); {_RETRAIN}")
        try:
            pipeline = pickle.loads(payload)
        except Exception as exc:  # a pickle can fail in many ways; all mean the file is unusable
            raise ModelError(f"shape model {path} is corrupted ({type(exc).__name__}); {_RETRAIN}") from None
        if not isinstance(pipeline, Pipeline):
            raise ModelError(f"shape model {path} is corrupted (payload is not a Pipeline); {_RETRAIN}")
        model = cls(stored_set, seed=int(header.get("seed", 0)))
        model.pipeline = pipeline
        model.samples = int(header.get("samples", 0))
        model._fitted = True
        return model
