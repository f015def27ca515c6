"""Pan's S-FRA vs SVM-FRA on cv2-drawn scenes (exact ground truth): accuracy, precision, centroids."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from vision_shapes import Drawn, pan_scene

from control.vision.classifier import ShapeClassifier
from control.vision.features import shape_features
from control.vision.segmentation import to_hsv
from control.vision.sfra import (
    PAN_EXPECTED_COLOURS,
    SfraDetection,
    SfraParams,
    colour_matches,
    mean_colour_hsv,
    otsu_contours,
    precision,
    sfra,
    svm_fra,
)

MATCH_PX = 3.0


def _samples(rng: np.random.Generator, scenes: int, interference: bool) -> tuple[np.ndarray, list[str]]:
    x, y = [], []
    for _ in range(scenes):
        image, truths = pan_scene(rng, interference)
        hsv = to_hsv(image)
        for contour in otsu_contours(image):
            m = cv2.moments(contour)
            u, v = m["m10"] / m["m00"], m["m01"] / m["m00"]
            hit = [t for t in truths if np.hypot(t.centroid[0] - u, t.centroid[1] - v) < MATCH_PX]
            if hit:
                x.append(shape_features(contour, hsv))
                y.append(hit[0].kind)
    return np.array(x), y


@pytest.fixture(scope="module")
def pan_model() -> ShapeClassifier:
    x, y = _samples(np.random.default_rng(100), 50, interference=False)
    assert len(y) == 200  # every drawn target is found by Otsu + border following
    return ShapeClassifier("pan", seed=0).fit(x, y)


def _score(detections: list[SfraDetection], truths: list[Drawn]) -> tuple[int, int, float]:
    tp = fp = 0
    worst = 0.0
    free = list(truths)
    for d in detections:
        hit = next((t for t in free if t.kind == d.label
                    and np.hypot(t.centroid[0] - d.centroid[0], t.centroid[1] - d.centroid[1]) < MATCH_PX), None)
        if hit is None:
            fp += 1
        else:
            tp += 1
            free.remove(hit)
            worst = max(worst, float(np.hypot(hit.centroid[0] - d.centroid[0], hit.centroid[1] - d.centroid[1])))
    return tp, fp, worst


def test_held_out_classification_accuracy_is_at_least_99_percent(pan_model: ShapeClassifier) -> None:
    x, y = _samples(np.random.default_rng(200), 40, interference=True)
    accuracy = float(np.mean(np.array(pan_model.predict(x)) == np.array(y)))
    assert len(y) >= 150 and accuracy >= 0.99


def test_without_interference_both_recognisers_are_precise(pan_model: ShapeClassifier) -> None:
    rng = np.random.default_rng(300)
    totals = {"sfra": [0, 0], "svm": [0, 0]}
    for _ in range(15):
        image, truths = pan_scene(rng, interference=False)
        for name, found in (("sfra", sfra(image, pan_model)), ("svm", svm_fra(image, pan_model))):
            tp, fp, worst = _score(found, truths)
            totals[name][0] += tp
            totals[name][1] += fp
            assert worst < 1.0  # eq. 11 centroid within a pixel of the drawn shape's mean pixel
    assert totals["sfra"][0] >= 0.98 * 60 and precision(*totals["sfra"]) >= 0.98
    assert precision(*totals["svm"]) >= 0.98


def test_with_interference_colour_verification_removes_the_false_positives(pan_model: ShapeClassifier) -> None:
    rng = np.random.default_rng(400)
    tp_s = fp_s = tp_v = fp_v = 0
    for _ in range(25):
        image, truths = pan_scene(rng, interference=True)
        a, b, _w = _score(sfra(image, pan_model), truths)
        c, d, _w = _score(svm_fra(image, pan_model), truths)
        tp_s, fp_s, tp_v, fp_v = tp_s + a, fp_s + b, tp_v + c, fp_v + d
    p_sfra, p_svm = precision(tp_s, fp_s), precision(tp_v, fp_v)
    assert tp_s >= 0.95 * 100  # S-FRA keeps (almost) every target
    assert p_sfra >= 0.98
    assert fp_v > 0 and p_svm <= p_sfra - 0.05


def test_colour_verification_is_eq_12_on_the_mean_colour() -> None:
    image = np.full((100, 100, 3), (200, 90, 30), np.uint8)  # blue paint
    image[:, 50:] = (40, 40, 210)  # red paint on the right half
    left = np.array([[[5, 5]], [[45, 5]], [[45, 95]], [[5, 95]]], np.int32)
    hsv = mean_colour_hsv(image, left)
    assert hsv is not None
    assert colour_matches(hsv, PAN_EXPECTED_COLOURS["cross"])
    assert not colour_matches(hsv, PAN_EXPECTED_COLOURS["triangle"])
    grey = np.full((100, 100, 3), 90, np.uint8)
    grey_hsv = mean_colour_hsv(grey, left)
    assert grey_hsv is not None and not any(colour_matches(grey_hsv, c) for c in PAN_EXPECTED_COLOURS.values())
    assert precision(0, 0) == 1.0 and precision(3, 1) == 0.75


def test_params_are_checked() -> None:
    image = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match="polarity"):
        otsu_contours(image, SfraParams(polarity="sideways"))
    with pytest.raises(ValueError, match="channel"):
        otsu_contours(image, SfraParams(channel="infrared"))
