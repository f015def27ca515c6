"""The shape classifier's model file: round trip, and one clear line for missing, stale or broken files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import sklearn

from control.vision import classifier as classifier_module
from control.vision.classifier import LABEL_SETS, ModelError, ShapeClassifier
from control.vision.features import FEATURE_NAMES


def _toy(label_set: str, seed: int = 0) -> tuple[np.ndarray, list[str]]:
    rng = np.random.default_rng(seed)
    labels = [LABEL_SETS[label_set][i % 4] for i in range(80)]
    x = rng.normal(size=(80, len(FEATURE_NAMES))) * 0.1
    x += np.array([LABEL_SETS[label_set].index(lab) for lab in labels])[:, None]  # well separated classes
    return x, labels


@pytest.fixture
def model_file(tmp_path: Path) -> Path:
    x, y = _toy("tsai")
    path = tmp_path / "models" / "shapes.model"
    ShapeClassifier("tsai", seed=7).fit(x, y).save(path)
    return path


def test_round_trip_predicts_the_same_and_keeps_the_header(model_file: Path) -> None:
    x, y = _toy("tsai", seed=1)
    loaded = ShapeClassifier.load(model_file, label_set="tsai")
    fresh = ShapeClassifier("tsai", seed=7).fit(*_toy("tsai"))
    assert loaded.predict(x) == fresh.predict(x)
    assert np.mean(np.array(loaded.predict(x)) == np.array(y)) == 1.0
    assert loaded.label_set == "tsai" and loaded.seed == 7 and loaded.samples == 80
    header = json.loads(model_file.read_bytes().partition(b"\n")[0])
    assert header["format"] == "visual-servo-hil/shape-model" and header["version"] == 1
    assert header["feature_names"] == list(FEATURE_NAMES) and header["sklearn"] == sklearn.__version__
    assert header["labels"] == list(LABEL_SETS["tsai"]) and len(header["payload_sha256"]) == 64
    assert loaded.predict(np.zeros((0, len(FEATURE_NAMES)))) == []


def test_pan_uses_geometry_only_and_scores_each_prediction() -> None:
    x, y = _toy("pan")
    model = ShapeClassifier("pan").fit(x, y)
    assert "value_inside" not in model.features and "circularity" in model.features
    scored = model.predict_scored(x[:4])
    assert [lab for lab, _s in scored] == y[:4] and all(np.isfinite(s) for _l, s in scored)


def test_missing_model_names_the_path_and_the_command(tmp_path: Path) -> None:
    path = tmp_path / "nope.model"
    with pytest.raises(ModelError) as err:
        ShapeClassifier.load(path)
    assert str(err.value) == f"no shape model at {path}: run `hil train-shapes`"


def _rewrite_header(path: Path, **changes: object) -> None:
    head, _sep, payload = path.read_bytes().partition(b"\n")
    header = {**json.loads(head), **changes}
    path.write_bytes(json.dumps(header).encode() + b"\n" + payload)


@pytest.mark.parametrize(("changes", "expected"), [
    ({"feature_version": 0}, "was trained for features v0, this bench computes features v1; retrain with"),
    ({"feature_names": ["circularity"]}, "was trained for features v1"),
    ({"version": 99}, "has file version 99"),
    ({"format": "something-else"}, "is not a shape model"),
    ({"sklearn": "0.1"}, "was trained with scikit-learn 0.1"),
])
def test_stale_models_are_refused_with_one_line(model_file: Path, changes: dict[str, object], expected: str) -> None:
    _rewrite_header(model_file, **changes)
    with pytest.raises(ModelError, match="retrain with `hil train-shapes`") as err:
        ShapeClassifier.load(model_file)
    assert expected in str(err.value) and "\n" not in str(err.value)


def test_a_model_of_the_other_label_set_is_refused(model_file: Path) -> None:
    with pytest.raises(ModelError, match="classifies the 'tsai' labels, not 'pan'"):
        ShapeClassifier.load(model_file, label_set="pan")


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty"])
def test_corrupted_models_are_refused_before_unpickling(model_file: Path, damage: str) -> None:
    data = model_file.read_bytes()
    if damage == "truncate":
        model_file.write_bytes(data[: len(data) - 50])
    elif damage == "flip":
        model_file.write_bytes(data[:-10] + bytes([data[-10] ^ 0xFF]) + data[-9:])
    elif damage == "garbage":
        model_file.write_bytes(b"\x80\x04not json at all")
    else:
        model_file.write_bytes(b"")
    with pytest.raises(ModelError, match="corrupted") as err:
        ShapeClassifier.load(model_file)
    assert "\n" not in str(err.value)


def test_a_bad_pickle_behind_a_valid_checksum_is_still_a_model_error(model_file: Path) -> None:
    import hashlib

    payload = b"not a pickle"
    _rewrite_header(model_file, payload_sha256=hashlib.sha256(payload).hexdigest())
    head = model_file.read_bytes().partition(b"\n")[0]
    model_file.write_bytes(head + b"\n" + payload)
    with pytest.raises(ModelError, match=r"corrupted \(UnpicklingError\)"):
        ShapeClassifier.load(model_file)


def test_fit_and_save_check_their_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown label set"):
        ShapeClassifier("coco")
    with pytest.raises(ValueError, match="features must be"):
        ShapeClassifier("tsai").fit(np.zeros((3, 2)), ["cube"] * 3)
    with pytest.raises(ValueError, match="not in label set"):
        ShapeClassifier("tsai").fit(np.zeros((2, len(FEATURE_NAMES))), ["cube", "circle"])
    with pytest.raises(ValueError, match="untrained"):
        ShapeClassifier("tsai").save(tmp_path / "m")
    assert classifier_module.MODEL_VERSION == 1


def test_an_untrained_model_or_wrong_feature_width_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="untrained shape classifier"):
        ShapeClassifier("tsai").predict(np.zeros((1, len(FEATURE_NAMES))))
    model = ShapeClassifier("tsai").fit(*_toy("tsai"))
    with pytest.raises(ValueError, match="features must be"):
        model.predict_scored(np.zeros((2, 3)))
