"""The shape classifier's model file: the training set, the SVM's settings and a check, in one .npz; no pickle.

Format "visual-servo-hil/shape-model" version 2, one `np.savez_compressed` archive read with
allow_pickle=False, so reading a file never runs code. Entries:

- `header`, uint8 (b,): the UTF-8 bytes of a JSON object -
    {"format": "visual-servo-hil/shape-model", "version": 2, "feature_version": FEATURE_VERSION,
     "feature_names": FEATURE_NAMES, "features_used": the SVM's columns (LABEL_SET_FEATURES),
     "label_set": "tsai" | "pan", "labels": the label set's labels, "samples": n, "seed": training seed,
     "sklearn": the scikit-learn version that trained it (told when the check fails),
     "pipeline": [{"step": "scale", "estimator": "StandardScaler", "params": {...}},
                  {"step": "svm", "estimator": "SVC", "params": {...}}]}
  where "params" is each step's `get_params(deep=False)` as plain JSON (C, gamma, kernel, class_weight, ...);
- `features`, float64 (n, len(features_used)): the training set as the SVM sees it, finite;
- `labels`, int64 (n,): each row's label, an index into the header's "labels";
- `decision`, float64 (n, classes), or (n,) with two classes (the classes in `labels`, sorted by
  name): the fitted pipeline's `decision_function(features)`, finite.

Why a training set and not the fitted SVC's arrays: `ShapeClassifier.load` refits the pipeline
through scikit-learn's public API (`set_params`, `fit`), never writing an estimator's private
attributes, and refuses the file unless the refit reproduces `decision` (within CHECK_RTOL).
LIBSVM repeats itself exactly for a fixed set and settings (`fit` trains on a C-ordered copy, the
layout a loaded file has, so the scaler's sums add in the same order); another scikit-learn or
numpy may not. A load takes about 12 ms for Tsai's 1,326
samples (a 160 kB file), 5 ms for Pan's 474. A version-1 file (a JSON line, then a pickled
Pipeline) is recognised by that line and refused unread. Every problem is one `ModelError`
line, never a traceback; this module checks the container, `ShapeClassifier.load` what the
header means.
"""

from __future__ import annotations

import json
import os
import shlex
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MODEL_FORMAT = "visual-servo-hil/shape-model"
MODEL_VERSION = 2
ENTRIES = ("header", "features", "labels", "decision")
#: a damaged or foreign archive fails in open-ended ways (zipfile.BadZipFile, zlib.error, EOFError,
#: ValueError for pickled data, UnicodeDecodeError, SyntaxError from the .npy header parser, MemoryError)
_READ_ERRORS = (Exception,)


class ModelError(Exception):
    """A shape model file that is missing, stale or corrupted; the message is one line."""


@dataclass(frozen=True)
class StoredModel:
    """A model file's contents: its header and its three arrays (see the module docstring)."""

    header: dict[str, Any]
    features: np.ndarray
    labels: np.ndarray
    decision: np.ndarray


def retrain_hint(path: Path, label_set: str | None) -> str:
    """The command that writes a fresh model to `path`, as `retrain with `hil train-shapes ...``."""
    labels = f" --labels {label_set}" if label_set else ""
    return f"retrain with `hil train-shapes{labels} --out {shlex.quote(str(path))}`"


def _label_hint(label_set: str | None, header: object, label_sets: Collection[str]) -> str | None:
    """The label set for a retrain command: the caller's, else the file header's if it is one of `label_sets`."""
    stored = header.get("label_set") if isinstance(header, dict) else None
    return label_set or (stored if stored in label_sets else None)


def _one_line(error: BaseException) -> str:
    """An exception's message on one line (numpy's and zipfile's may span several)."""
    return " ".join(str(error).split()) or type(error).__name__


def write_model_file(path: Path, stored: StoredModel) -> None:
    """Write `stored` to `path` (parent directories created), replacing it atomically.

    Raises ModelError for NaN/inf arrays or a header that is not plain JSON.
    """
    path = Path(path)
    arrays = {"features": np.ascontiguousarray(stored.features, dtype=np.float64),
              "labels": np.ascontiguousarray(stored.labels, dtype=np.int64),
              "decision": np.ascontiguousarray(stored.decision, dtype=np.float64)}
    for name in ("features", "decision"):
        if not np.all(np.isfinite(arrays[name])):
            raise ModelError(f"shape model {path}: not saved, the {name} contain NaN or inf")
    try:
        text = json.dumps(stored.header, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise ModelError(f"shape model {path}: not saved, the header is not plain JSON ({_one_line(error)})") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as file:
        np.savez_compressed(file, header=np.frombuffer(text.encode(), dtype=np.uint8), **arrays)
    os.replace(temporary, path)


def _refuse_version_1(path: Path, blob: bytes, label_set: str | None, label_sets: Collection[str]) -> None:
    """Raise the ModelError for a file that starts with a JSON line (version 1's header), reading no further."""
    try:
        header = json.loads(blob.partition(b"\n")[0].decode())
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != MODEL_FORMAT:
        raise ModelError(f"shape model {path} is corrupted (not an .npz archive); {retrain_hint(path, label_set)}")
    retrain = retrain_hint(path, _label_hint(label_set, header, label_sets))
    raise ModelError(f"shape model {path} is a version {header.get('version')} file (a pickled scikit-learn "
                     f"Pipeline, which this bench no longer loads: unpickling can run code); {retrain}")


def read_model_file(path: Path, label_set: str | None = None, label_sets: Collection[str] = ()) -> StoredModel:
    """The header and arrays of the model at `path`, checked for format, version, dtypes, shapes and NaN.

    `label_set` (the caller's, if known; else the header's, if one of `label_sets`) only goes into the
    messages' retrain command.
    """
    path = Path(path)
    retrain = retrain_hint(path, label_set)
    try:
        with open(path, "rb") as file:
            start = file.read(1)
    except FileNotFoundError:
        raise ModelError(f"no shape model at {path}: run {retrain.removeprefix('retrain with ')}") from None
    except OSError as exc:
        raise ModelError(f"cannot read shape model {path}: {exc.strerror or exc}") from None
    if start == b"{":
        _refuse_version_1(path, path.read_bytes()[:65536], label_set, label_sets)
    try:
        with np.load(path, allow_pickle=False) as archive:
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise ModelError(f"shape model {path} is corrupted (a bare .npy array, no header); {retrain}")
            missing = [name for name in ENTRIES if name not in archive.files]
            if missing:
                raise ModelError(f"shape model {path} is corrupted (no {', '.join(missing)} entry); {retrain}")
            raw, features, labels, decision = (archive[name] for name in ENTRIES)
    except ModelError:
        raise
    except _READ_ERRORS as error:
        raise ModelError(f"shape model {path} is corrupted ({_one_line(error)}); {retrain}") from None
    try:
        header = json.loads(raw.tobytes().decode()) if raw.dtype == np.uint8 and raw.ndim == 1 else None
    except ValueError:
        header = None
    if not isinstance(header, dict):
        raise ModelError(f"shape model {path} is corrupted (the header is not a JSON object); {retrain}")
    retrain = retrain_hint(path, _label_hint(label_set, header, label_sets))
    if header.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path} is not a shape model (format {header.get('format')!r}); {retrain}")
    if header.get("version") != MODEL_VERSION:
        raise ModelError(f"shape model {path} has file version {header.get('version')}, this bench reads "
                         f"version {MODEL_VERSION}; {retrain}")
    _check_arrays(path, header, features, labels, decision, retrain)
    return StoredModel(header, features, labels, decision)


def _check_arrays(path: Path, header: dict[str, Any], features: np.ndarray, labels: np.ndarray,
                  decision: np.ndarray, retrain: str) -> None:
    """Raise a ModelError unless the arrays have the documented dtypes, shapes and values."""
    problem = None
    n = features.shape[0] if features.ndim == 2 else -1
    names = header.get("labels")
    if features.dtype != np.float64 or features.ndim != 2 or n < 1:
        problem = f"features are {features.dtype} {features.shape}, not float64 (n, columns)"
    elif labels.dtype.kind not in "iu" or labels.shape != (n,):
        problem = f"labels are {labels.dtype} {labels.shape}, not integers ({n},)"
    elif decision.dtype != np.float64 or decision.ndim not in (1, 2) or decision.shape[0] != n:
        problem = f"decision is {decision.dtype} {decision.shape}, not float64 ({n}, classes)"
    elif not isinstance(names, list) or labels.min() < 0 or labels.max() >= len(names):
        problem = "labels index outside the header's labels"
    elif header.get("samples") != n:
        problem = f"the header counts {header.get('samples')} samples, the arrays hold {n}"
    elif not (np.all(np.isfinite(features)) and np.all(np.isfinite(decision))):
        problem = "NaN or inf in the features or decision values"
    if problem:
        raise ModelError(f"shape model {path} is corrupted ({problem}); {retrain}")
