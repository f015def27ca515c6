"""The shape classifier's model file: round trip, no pickle, and one clear line for missing, stale or broken files."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sklearn

from control.vision import classifier as classifier_module
from control.vision.classifier import LABEL_SETS, ModelError, ShapeClassifier
from control.vision.features import FEATURE_NAMES
from control.vision.shape_model_file import ENTRIES


def _toy(label_set: str, seed: int = 0, n: int = 80) -> tuple[np.ndarray, list[str]]:
    rng = np.random.default_rng(seed)
    labels = [LABEL_SETS[label_set][i % 4] for i in range(n)]
    x = rng.normal(size=(n, len(FEATURE_NAMES))) * 0.1
    x += np.array([LABEL_SETS[label_set].index(lab) for lab in labels])[:, None]  # well separated classes
    return x, labels


def _held_out() -> np.ndarray:
    """Rows all over the classes' range, near the boundaries too, so a different SVM would show."""
    rng = np.random.default_rng(99)
    return rng.uniform(-0.5, 3.5, size=(300, 1)) + rng.normal(size=(300, len(FEATURE_NAMES))) * 0.3


@pytest.fixture
def model_file(tmp_path: Path) -> Path:
    x, y = _toy("tsai")
    path = tmp_path / "models" / "shapes.model"
    ShapeClassifier("tsai", seed=7).fit(x, y).save(path)
    return path


def _entries(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def _header(path: Path) -> dict[str, Any]:
    return json.loads(_entries(path)["header"].tobytes())


def _rewrite(path: Path, header: dict[str, Any] | None = None, **arrays: np.ndarray) -> None:
    """Rewrite the model file with header keys and entries replaced (a None header value drops the key)."""
    entries = _entries(path)
    changed = {**_header(path), **(header or {})}
    changed = {key: value for key, value in changed.items() if value is not None}
    entries["header"] = np.frombuffer(json.dumps(changed).encode(), dtype=np.uint8)
    entries.update(arrays)
    with open(path, "wb") as file:
        np.savez(file, **entries)


def _refused(path: Path, label_set: str | None = None) -> str:
    with pytest.raises(ModelError) as err:
        ShapeClassifier.load(path, label_set)
    message = str(err.value)
    assert "\n" not in message
    return message


@pytest.fixture
def no_pickle(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if anything unpickles."""
    def refuse(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("pickle was called")
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)


def test_round_trip_predicts_the_same_and_keeps_the_header(model_file: Path, no_pickle: None) -> None:
    x, y = _toy("tsai", seed=1)
    loaded = ShapeClassifier.load(model_file, label_set="tsai")
    fresh = ShapeClassifier("tsai", seed=7).fit(*_toy("tsai"))
    assert loaded.predict(_held_out()) == fresh.predict(_held_out())
    assert loaded.predict_scored(_held_out()) == fresh.predict_scored(_held_out())  # to the last bit
    assert np.mean(np.array(loaded.predict(x)) == np.array(y)) == 1.0
    assert loaded.label_set == "tsai" and loaded.seed == 7 and loaded.samples == 80
    entries = _entries(model_file)
    assert sorted(entries) == sorted(ENTRIES)
    assert entries["features"].dtype == np.float64 and entries["features"].shape == (80, len(FEATURE_NAMES))
    assert entries["labels"].dtype == np.int64 and entries["decision"].shape == (80, 4)
    header = _header(model_file)
    assert header["format"] == "visual-servo-hil/shape-model" and header["version"] == 2
    assert header["feature_names"] == list(FEATURE_NAMES) and header["sklearn"] == sklearn.__version__
    assert header["labels"] == list(LABEL_SETS["tsai"]) and header["samples"] == 80
    svm = header["pipeline"][1]
    assert svm["step"] == "svm" and svm["estimator"] == "SVC"
    assert svm["params"]["C"] == 10.0 and svm["params"]["class_weight"] == "balanced"
    assert loaded.predict(np.zeros((0, len(FEATURE_NAMES)))) == []
    again = model_file.with_name("again.model")
    loaded.save(again)
    assert all(np.array_equal(_entries(again)[k], entries[k]) for k in ENTRIES if k != "header")
    assert not list(model_file.parent.glob("*.tmp"))


def test_pan_uses_geometry_only_and_scores_each_prediction(tmp_path: Path) -> None:
    x, y = _toy("pan")
    model = ShapeClassifier("pan").fit(x, y)
    assert "value_inside" not in model.features and "circularity" in model.features
    scored = model.predict_scored(x[:4])
    assert [lab for lab, _s in scored] == y[:4] and all(np.isfinite(s) for _l, s in scored)
    model.save(tmp_path / "pan.model")
    assert _entries(tmp_path / "pan.model")["features"].shape == (80, 10)  # only the columns the SVM sees
    assert ShapeClassifier.load(tmp_path / "pan.model", "pan").predict(_held_out()) == model.predict(_held_out())


def test_missing_model_names_the_path_and_the_command(tmp_path: Path) -> None:
    path = tmp_path / "nope.model"
    assert _refused(path) == f"no shape model at {path}: run `hil train-shapes --out {path}`"
    assert _refused(path, "pan") == f"no shape model at {path}: run `hil train-shapes --labels pan --out {path}`"


@pytest.mark.parametrize(("changes", "expected"), [
    ({"feature_version": 0}, "was trained for features v0, this bench computes features v1"),
    ({"feature_names": ["circularity"]}, "was trained for features v1"),
    ({"features_used": ["circularity"]}, "was trained on other features than features v1 uses for 'tsai'"),
    ({"version": 99}, "has file version 99, this bench reads version 2"),
    ({"format": "something-else"}, "is not a shape model"),
    ({"label_set": "coco"}, "has an unknown label set 'coco'"),
    ({"samples": 79}, "the header counts 79 samples, the arrays hold 80"),
    ({"pipeline": None}, "no valid pipeline settings"),
    ({"pipeline": [{"step": "scale", "estimator": "MinMaxScaler", "params": {}}]},
     "holds the pipeline scale=MinMaxScaler, this bench builds scale=StandardScaler, svm=SVC"),
    ({"pipeline": [{"step": "scale", "estimator": "StandardScaler", "params": {}},
                   {"step": "svm", "estimator": "SVC", "params": {"warp": 9}}]}, "sets svm__warp, which this"),
    ({"pipeline": [{"step": "scale", "estimator": "StandardScaler", "params": {}},
                   {"step": "svm", "estimator": "SVC", "params": {"C": -1}}]},
     "cannot be refitted (The 'C' parameter of SVC must be"),
    ({"pipeline": [{"step": "scale", "estimator": "StandardScaler", "params": {}},
                   {"step": "svm", "estimator": "SVC", "params": {"C": 0.01}}]},
     f"does not reproduce its decision values when refitted (trained with scikit-learn {sklearn.__version__}"),
])
def test_stale_models_are_refused_with_one_line(model_file: Path, changes: dict[str, object], expected: str) -> None:
    _rewrite(model_file, changes)
    message = _refused(model_file)
    labels = "" if changes.get("label_set") == "coco" else " --labels tsai"
    assert expected in message and message.endswith(f"retrain with `hil train-shapes{labels} --out {model_file}`")


def test_another_sklearn_loads_if_its_refit_reproduces_the_decision_values(model_file: Path) -> None:
    _rewrite(model_file, {"sklearn": "0.1"})
    assert ShapeClassifier.load(model_file).samples == 80
    decision = _entries(model_file)["decision"]
    decision[5, 2] += 1e-3
    _rewrite(model_file, decision=decision)
    message = _refused(model_file)
    assert "does not reproduce its decision values" in message
    assert f"trained with scikit-learn 0.1, this bench has {sklearn.__version__}" in message


def test_a_model_of_the_other_label_set_is_refused(model_file: Path) -> None:
    assert "classifies the 'tsai' labels, not 'pan'; retrain with `hil train-shapes --labels pan" in _refused(
        model_file, "pan")


@pytest.mark.parametrize(("entry", "value", "expected"), [
    ("features", np.zeros((80, 14), dtype=np.float32), "features are float32 (80, 14), not float64"),
    ("labels", np.zeros(80, dtype=np.float64), "labels are float64 (80,), not integers"),
    ("labels", np.full(80, 4, dtype=np.int64), "labels index outside the header's labels"),
    ("decision", np.zeros((79, 4)), "decision is float64 (79, 4)"),
    ("decision", np.full((80, 4), np.nan), "NaN or inf in the features or decision values"),
])
def test_arrays_of_the_wrong_type_shape_or_values_are_refused(model_file: Path, entry: str, value: np.ndarray,
                                                              expected: str) -> None:
    _rewrite(model_file, **{entry: value})
    assert f"is corrupted ({expected}" in _refused(model_file)


def test_every_flipped_byte_is_refused_in_one_line_or_changes_nothing(model_file: Path, no_pickle: None) -> None:
    data = model_file.read_bytes()
    reference = ShapeClassifier.load(model_file).predict(_held_out())
    loaded = 0
    for i in range(0, len(data), 11):
        model_file.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
        try:
            model = ShapeClassifier.load(model_file)
        except ModelError as err:
            assert "\n" not in str(err) and "retrain with `hil train-shapes" in str(err)
            continue
        assert model.predict(_held_out()) == reference, f"byte {i}"  # a zip time stamp, say
        loaded += 1
    assert loaded < len(data) // 11 // 10


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "npy"])
def test_corrupted_models_are_refused_in_one_line(model_file: Path, damage: str, no_pickle: None) -> None:
    data = model_file.read_bytes()
    if damage == "truncate":
        model_file.write_bytes(data[: len(data) - 50])
    elif damage == "garbage":
        model_file.write_bytes(b"\x80\x04not json at all")
    elif damage == "empty":
        model_file.write_bytes(b"")
    else:
        with open(model_file, "wb") as file:
            np.save(file, np.zeros(3))
    message = _refused(model_file, "tsai")
    assert message.startswith(f"shape model {model_file} is corrupted (")
    assert message.endswith(f"retrain with `hil train-shapes --labels tsai --out {model_file}`")


def test_an_unreadable_path_says_so(tmp_path: Path) -> None:
    assert _refused(tmp_path) == f"cannot read shape model {tmp_path}: Is a directory"


def _version_1_file(path: Path, label_set: str = "pan") -> None:
    """A model file as version 1 wrote it: a JSON header line, then a pickled Pipeline."""
    model = ShapeClassifier(label_set).fit(*_toy(label_set))
    header = {"format": "visual-servo-hil/shape-model", "version": 1, "label_set": label_set, "samples": 80}
    path.write_bytes(json.dumps(header).encode() + b"\n" + pickle.dumps(model.pipeline))


def test_a_version_1_pickle_file_is_refused_unread(tmp_path: Path, no_pickle: None) -> None:
    path = tmp_path / "shapes-pan-v1.model"
    _version_1_file(path)
    message = _refused(path)
    assert message == (f"shape model {path} is a version 1 file (a pickled scikit-learn Pipeline, which this bench "
                       "no longer loads: unpickling can run code); retrain with "
                       f"`hil train-shapes --labels pan --out {path}`")
    assert _refused(path, "tsai").endswith("`hil train-shapes --labels tsai --out " + str(path) + "`")
    path.write_bytes(b'{"format": "other"}\n' + pickle.dumps([1]))
    assert "is corrupted (not an .npz archive)" in _refused(path)


def test_an_archive_holding_an_object_array_is_refused_without_unpickling(model_file: Path, no_pickle: None) -> None:
    entries = _entries(model_file)
    entries["features"] = np.array([{"run": "code"}], dtype=object)
    with open(model_file, "wb") as file:
        np.savez(file, **entries)  # saving an object array pickles it; loading must not
    assert "allow_pickle=False" in _refused(model_file)
    assert "pickle" not in vars(classifier_module)


def test_fit_and_save_refuse_nan_and_check_their_input(tmp_path: Path) -> None:
    x, y = _toy("tsai")
    x[3, 0] = np.nan
    with pytest.raises(ValueError, match="features hold 1 NaN or inf values in the columns the SVM sees"):
        ShapeClassifier("tsai").fit(x, y)
    x, y = _toy("pan")
    x[3, 12] = np.inf
    ShapeClassifier("pan").fit(x, y)  # Pan's SVM does not see value_contrast
    model = ShapeClassifier("tsai").fit(*_toy("tsai"))
    model._training.features[0, 0] = np.nan  # a training set damaged after fitting
    with pytest.raises(ModelError, match="not saved, the features contain NaN or inf"):
        model.save(tmp_path / "m")
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="unknown label set"):
        ShapeClassifier("coco")
    with pytest.raises(ValueError, match="features must be"):
        ShapeClassifier("tsai").fit(np.zeros((3, 2)), ["cube"] * 3)
    with pytest.raises(ValueError, match="not in label set"):
        ShapeClassifier("tsai").fit(np.zeros((2, len(FEATURE_NAMES))), ["cube", "circle"])
    with pytest.raises(ValueError, match="3 feature rows but 2 labels"):
        ShapeClassifier("tsai").fit(np.zeros((3, len(FEATURE_NAMES))), ["cube", "sphere"])
    with pytest.raises(ValueError, match="untrained"):
        ShapeClassifier("tsai").save(tmp_path / "m")
    assert classifier_module.MODEL_VERSION == 2


def test_an_untrained_model_or_wrong_feature_width_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="untrained shape classifier"):
        ShapeClassifier("tsai").predict(np.zeros((1, len(FEATURE_NAMES))))
    model = ShapeClassifier("tsai").fit(*_toy("tsai"))
    with pytest.raises(ValueError, match="features must be"):
        model.predict_scored(np.zeros((2, 3)))
