"""SVM shape classifier (Tsai et al. 2015 Section II-B; Pan et al. 2018 S-FRA) and its model file.

scikit-learn's SVC is LIBSVM (opencv-python-headless has no cv2.ml): an RBF kernel on
standardised features, balanced class weights. Two label sets: "tsai" (sphere, cube,
round_hole, square_hole) and "pan" (circle, square, triangle, cross).

Model file (`save`/`load`): format "visual-servo-hil/shape-model" version 2, an .npz of the
training set, the pipeline's settings and its decision values, read without pickle (format in
control/vision/shape_model_file.py). `load` refits the pipeline and refuses the file unless the
decision values come back; stale features or label sets and version-1 (pickle) files are refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import sklearn
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from control.vision.features import FEATURE_NAMES, FEATURE_VERSION, GEOMETRIC_FEATURE_NAMES
from control.vision.shape_model_file import (
    MODEL_FORMAT,
    MODEL_VERSION,
    ModelError,
    StoredModel,
    read_model_file,
    retrain_hint,
    write_model_file,
)
from control.vision.svc_direct import DirectSVCPredict

__all__ = ["LABEL_SETS", "LABEL_SET_FEATURES", "MODEL_FORMAT", "MODEL_VERSION", "ModelError", "ShapeClassifier"]

LABEL_SETS: dict[str, tuple[str, ...]] = {
    "tsai": ("sphere", "cube", "round_hole", "square_hole"),
    "pan": ("circle", "square", "triangle", "cross"),
}
#: the features each label set's SVM sees: Tsai's needs appearance (hole vs solid); Pan's
#: shapes each have one colour, so its SVM sees geometry only and colour stays with eq. 12
LABEL_SET_FEATURES: dict[str, tuple[str, ...]] = {"tsai": FEATURE_NAMES, "pan": GEOMETRIC_FEATURE_NAMES}
#: how close a refit's decision values must come to the stored ones (LIBSVM repeats itself exactly)
CHECK_RTOL = 1e-7
CHECK_ATOL = 1e-9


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
        self._direct: DirectSVCPredict | None = None

    def fit(self, features: np.ndarray, labels: Sequence[str]) -> ShapeClassifier:
        """Train on an (n, len(FEATURE_NAMES)) array and n labels from this label set."""
        x = np.asarray(features, dtype=float)
        if x.ndim != 2 or x.shape[1] != len(FEATURE_NAMES):
            raise ValueError(f"features must be (n, {len(FEATURE_NAMES)}), got {x.shape}")
        unknown = sorted(set(labels) - set(self.labels))
        if unknown:
            raise ValueError(f"labels {unknown} are not in label set {self.label_set!r}")
        if len(labels) != len(x):
            raise ValueError(f"{len(x)} feature rows but {len(labels)} labels")
        inputs = x[:, self._columns]
        bad = int(np.sum(~np.isfinite(inputs)))
        if bad:
            raise ValueError(f"features hold {bad} NaN or inf values in the columns the SVM sees")
        self._fit_inputs(inputs, np.array([self.labels.index(lab) for lab in labels], dtype=np.int64))
        return self

    def _fit_inputs(self, inputs: np.ndarray, label_index: np.ndarray) -> np.ndarray:
        """Fit the pipeline on the SVM's columns and label indices; keep both and the decision values on
        them (the model file stores all three) and return the decision values."""
        inputs = np.array(inputs, dtype=np.float64, order="C")  # a copy in the layout a loaded file has
        self.pipeline.fit(inputs, [self.labels[i] for i in label_index])
        decision = self.pipeline.decision_function(inputs)
        self._training = StoredModel({}, inputs, label_index, decision)
        self.samples = len(inputs)
        self._fitted = True
        self._direct = DirectSVCPredict.of(self._step("svm"))
        return decision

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
        """Labels of an (n, len(FEATURE_NAMES)) array (an empty list for n = 0).

        The same labels as `self.pipeline.predict`, which spends most of a call on scikit-learn's
        per-call input checks: the scaling step's arithmetic is done here (`_scaled`) and the SVC's
        own `predict` is called once on all rows; rows that are finite go straight to its LIBSVM model
        (`DirectSVCPredict`), or, for a model that cannot, through `SVC.predict` with scikit-learn's finiteness
        check and parameter validation switched off (`sklearn.config_context`); a row that is not finite goes
        through the checks, which refuse it as before.
        """
        x = self._inputs(features)
        if x is None:
            return []
        scaled, svm = self._scaled(x), self._step("svm")
        if not np.isfinite(scaled).all():
            return [str(v) for v in svm.predict(scaled)]
        direct = self._direct
        if direct is not None and direct.serves(svm) and scaled.shape[1] == direct.n_features:
            return [str(v) for v in direct.predict(scaled)]
        with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
            return [str(v) for v in svm.predict(scaled)]

    def _step(self, name: str) -> Any:
        """The pipeline's step `name` (what `named_steps[name]` is, without building its Bunch every call)."""
        return dict(self.pipeline.steps)[name]

    def _scaled(self, x: np.ndarray) -> np.ndarray:
        """The scaling step's output on the SVM's columns: `StandardScaler.transform`'s arithmetic on a
        float64 copy (subtract the mean, then divide by the scale), without its validation; C-ordered, as
        the SVC wants it (its input check would copy it otherwise)."""
        scaler = self._step("scale")
        out = np.array(x, dtype=np.float64, order="C")
        if scaler.with_mean:
            out -= scaler.mean_
        if scaler.with_std:
            out /= scaler.scale_
        return out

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
        """The model file's header: versions, label set, sample count and every pipeline step's settings."""
        steps = [{"step": name, "estimator": type(est).__name__, "params": est.get_params(deep=False)}
                 for name, est in self.pipeline.steps]
        return {"format": MODEL_FORMAT, "version": MODEL_VERSION, "feature_version": FEATURE_VERSION,
                "feature_names": list(FEATURE_NAMES),
                "features_used": list(self.features), "label_set": self.label_set, "labels": list(self.labels),
                "sklearn": sklearn.__version__, "seed": self.seed, "samples": self.samples, "pipeline": steps}

    def save(self, path: Path) -> None:
        """Write the model file to `path` (parent directories are created; the write is atomic).

        Raises ModelError if the training set or the decision values hold NaN or inf.
        """
        if not self._fitted:
            raise ValueError("cannot save an untrained shape classifier")
        stored = self._training
        write_model_file(Path(path), StoredModel(self.header(), stored.features, stored.labels, stored.decision))

    @classmethod
    def load(cls, path: Path, label_set: str | None = None) -> ShapeClassifier:
        """Read a model written by `save`, refitted and checked; raises ModelError (one line) if unusable.

        `label_set`, if given, must match. No file's content is ever unpickled.
        """
        path = Path(path)
        stored = read_model_file(path, label_set, LABEL_SETS)
        header = stored.header
        stored_set = header.get("label_set")
        retrain = retrain_hint(path, label_set or (stored_set if stored_set in LABEL_SETS else None))
        if header.get("feature_version") != FEATURE_VERSION or header.get("feature_names") != list(FEATURE_NAMES):
            raise ModelError(f"shape model {path} was trained for features v{header.get('feature_version')}, "
                             f"this bench computes features v{FEATURE_VERSION}; {retrain}")
        if stored_set not in LABEL_SETS or header.get("labels") != list(LABEL_SETS[stored_set]):
            raise ModelError(f"shape model {path} has an unknown label set {stored_set!r}; {retrain}")
        if label_set is not None and stored_set != label_set:
            raise ModelError(f"shape model {path} classifies the {stored_set!r} labels, not {label_set!r}; {retrain}")
        used = LABEL_SET_FEATURES[stored_set]
        if header.get("features_used") != list(used) or stored.features.shape[1] != len(used):
            raise ModelError(f"shape model {path} was trained on other features than features v{FEATURE_VERSION} "
                             f"uses for {stored_set!r}; {retrain}")
        seed = header.get("seed", 0)
        model = cls(stored_set, seed=seed if isinstance(seed, int) else 0)
        model._apply_settings(path, header.get("pipeline"), retrain)
        try:
            decision = model._fit_inputs(stored.features, stored.labels.astype(np.int64))
        except (TypeError, ValueError) as exc:  # sklearn's parameter checks, or one class only
            message = " ".join(str(exc).split())
            raise ModelError(f"shape model {path} cannot be refitted ({message}); {retrain}") from None
        if decision.shape != stored.decision.shape or not np.allclose(decision, stored.decision, rtol=CHECK_RTOL,
                                                                        atol=CHECK_ATOL):
            raise ModelError(f"shape model {path} does not reproduce its decision values when refitted (trained "
                             f"with scikit-learn {header.get('sklearn')}, this bench has {sklearn.__version__}); "
                             f"{retrain}")
        return model

    def _apply_settings(self, path: Path, steps: object, retrain: str) -> None:
        """Set the file's step parameters on this classifier's own pipeline (same steps, same estimators)."""
        if not isinstance(steps, list) or not all(isinstance(step, dict) and isinstance(step.get("params"), dict)
                                                  for step in steps):
            raise ModelError(f"shape model {path} is corrupted (no valid pipeline settings); {retrain}")
        ours = ", ".join(f"{name}={type(est).__name__}" for name, est in self.pipeline.steps)
        theirs = ", ".join(f"{step.get('step')}={step.get('estimator')}" for step in steps)
        if theirs != ours:
            raise ModelError(f"shape model {path} holds the pipeline {theirs}, this bench builds {ours}; {retrain}")
        params = {f"{step['step']}__{key}": value for step in steps for key, value in step["params"].items()}
        unknown = sorted(set(params) - set(self.pipeline.get_params(deep=True)))
        if unknown:
            raise ModelError(f"shape model {path} sets {', '.join(unknown)}, which this scikit-learn "
                             f"({sklearn.__version__}) does not have; {retrain}")
        self.pipeline.set_params(**params)
