"""The direct LIBSVM predict gives the labels SVC.predict gives, and steps aside where it cannot."""

from __future__ import annotations

import pickle

import numpy as np
from sklearn.svm import SVC, SVR, NuSVC

from control.vision.classifier import ShapeClassifier
from control.vision.svc_direct import DirectSVCPredict
from hil.tools.shape_dataset import generate


def test_direct_predict_is_svc_predict_on_the_training_and_held_out_rows() -> None:
    for label_set in ("tsai", "pan"):
        data = generate(3, 3, label_set)
        model = ShapeClassifier(label_set).fit(data.features, data.labels)
        svm = model.pipeline.named_steps["svm"]
        direct = DirectSVCPredict.of(svm)
        assert direct is not None and direct.serves(svm)
        for features in (data.features, generate(5, 3, label_set).features):
            scaled = model._scaled(model._inputs(features))
            assert np.array_equal(direct.predict(scaled), svm.predict(scaled))
            assert [direct.predict(row[None])[0] for row in scaled] == list(svm.predict(scaled))


def test_direct_predict_is_svc_predict_near_the_decision_boundaries() -> None:
    rng = np.random.default_rng(5)
    x = rng.normal(size=(300, 4))
    y = np.where(x[:, 0] + 0.3 * x[:, 1] > 0, "a", np.where(x[:, 2] > 0.2, "b", "c"))
    svm = SVC(kernel="rbf", C=3.0, gamma="scale", class_weight="balanced").fit(x, y)
    direct = DirectSVCPredict.of(svm)
    assert direct is not None
    probe = np.ascontiguousarray(np.concatenate([rng.normal(size=(2000, 4)), x + 1e-12]))
    assert np.array_equal(direct.predict(probe), svm.predict(probe))


def test_no_direct_predict_for_what_svc_predict_does_otherwise() -> None:
    rng = np.random.default_rng(6)
    x, y = rng.normal(size=(60, 3)), np.repeat(["a", "b", "c"], 20)
    assert DirectSVCPredict.of(SVC(break_ties=True).fit(x, y)) is None
    assert DirectSVCPredict.of(SVC(kernel=lambda a, b: a @ b.T).fit(x, y)) is None
    assert DirectSVCPredict.of(SVC()) is None  # not fitted


def test_a_refit_outside_the_classifier_is_not_served_by_the_old_model() -> None:
    data = generate(3, 3, "tsai")
    model = ShapeClassifier("tsai").fit(data.features, data.labels)
    svm = model.pipeline.named_steps["svm"]
    other = generate(4, 3, "tsai")
    model.pipeline.fit(other.features[:, model._columns], other.labels)
    assert not model._direct.serves(svm)
    assert model.predict(data.features) == [str(v) for v in model.pipeline.predict(data.features)]


def test_a_nu_svc_is_served_and_a_regressor_is_not() -> None:
    rng = np.random.default_rng(7)
    x, y = rng.normal(size=(90, 3)), np.repeat(["a", "b", "c"], 30)
    nu = NuSVC(nu=0.3).fit(x, y)
    direct = DirectSVCPredict.of(nu)
    assert direct is not None
    probe = np.ascontiguousarray(rng.normal(size=(500, 3)))
    assert np.array_equal(direct.predict(probe), nu.predict(probe))
    assert DirectSVCPredict.of(SVR().fit(x, rng.normal(size=90))) is None


def test_a_pickled_classifier_keeps_its_direct_predict() -> None:
    """A classifier sent to another process (pickled) still serves its SVC directly, with the same labels."""
    data = generate(3, 3, "tsai")
    model = ShapeClassifier("tsai").fit(data.features, data.labels)
    copy = pickle.loads(pickle.dumps(model))
    assert copy._direct is not None and copy._direct.serves(copy.pipeline.named_steps["svm"])
    held_out = generate(4, 3, "tsai").features
    assert copy.predict(held_out) == model.predict(held_out) == [str(v) for v in model.pipeline.predict(held_out)]
