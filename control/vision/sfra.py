"""Pan et al. 2018's synthetic feature recognition algorithm (S-FRA) and its SVM-only baseline.

S-FRA: Otsu threshold of the grey image (Otsu 1979), Suzuki border following of the
foreground (`cv2.findContours`, Suzuki and Abe 1985), SVM classification of each contour
into circle / square / triangle / cross, then colour verification (eq. 12): the mean colour
Q = (R, G, B) of the contour's pixels, seen in HSV, must fall in the colour class expected
for the predicted label, with a hue tolerance. The centroid is eq. 11, the mean of the
region's pixel coordinates. `svm_fra` is the same without colour verification (Pan's
SVM-FRA), which admits interference of the right shape and the wrong colour.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from control.vision.classifier import ShapeClassifier
from control.vision.contours import fill_contour, region_centroid, touches_border
from control.vision.features import shape_features
from control.vision.segmentation import (
    BLUE,
    DEFAULT_COLOURS,
    GREEN,
    RED,
    YELLOW,
    ColourClass,
    check_bgr,
    colour_mask,
    to_hsv,
)

#: Pan's four feature points, one colour each, as the work cell paints them (configurable per call)
PAN_EXPECTED_COLOURS: dict[str, ColourClass] = {"triangle": RED, "circle": GREEN, "cross": BLUE, "square": YELLOW}


@dataclass(frozen=True)
class SfraParams:
    """Thresholding, area filter [px^2] and colour-verification tolerances (hue in OpenCV units, 0-179).

    `channel` is the image Otsu thresholds: "grey" (Pan's literal choice; a yellow mark on a
    light table nearly vanishes in it), "saturation", or "ink" = max(S, 255 - V), which is
    high for anything coloured or dark on a light, unsaturated table (the default).
    `split_by_colour`: S-FRA follows borders in the Otsu foreground of each expected colour's
    candidate region (foreground AND the class's HSV mask), so a target touching a dark cable
    stays a contour of its own; SVM-FRA always follows the plain Otsu foreground.
    `drop_border` discards contours touching the image edge (cut-off shapes).
    `polarity` picks the Otsu foreground: "dark" (objects darker than the background),
    "bright", or "auto" (whichever side of the threshold is the smaller part of the image).
    """

    channel: str = "ink"
    blur_px: int = 5
    polarity: str = "auto"
    min_area: float = 150.0
    max_area: float = 0.2 * 640 * 480
    hue_tolerance: float = 4.0
    min_saturation: float = 70.0
    min_value: float = 40.0
    split_by_colour: bool = True
    drop_border: bool = True


@dataclass(frozen=True, eq=False)
class SfraDetection:
    """A recognised feature point: label, verified colour (None from SVM-FRA), centroid (u, v) [px]."""

    label: str
    colour: str | None
    centroid: tuple[float, float]
    contour: np.ndarray
    area: float
    score: float


def _channel(image_bgr: np.ndarray, hsv: np.ndarray, channel: str) -> np.ndarray:
    if channel == "grey":
        return cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    if channel == "saturation":
        return hsv[..., 1]
    if channel == "ink":
        return np.maximum(hsv[..., 1], 255 - hsv[..., 2])
    raise ValueError(f"channel must be grey, saturation or ink, not {channel!r}")


def threshold_channel(image_bgr: np.ndarray, channel: str) -> np.ndarray:
    """The single-channel uint8 image Otsu thresholds: "grey", "saturation" or "ink" (see SfraParams)."""
    return _channel(check_bgr(image_bgr), to_hsv(image_bgr), channel)


def _foreground(image_bgr: np.ndarray, hsv: np.ndarray, params: SfraParams) -> np.ndarray:
    if params.polarity not in ("dark", "bright", "auto"):
        raise ValueError(f"polarity must be dark, bright or auto, not {params.polarity!r}")
    grey = _channel(image_bgr, hsv, params.channel)
    if params.blur_px > 1:
        k = params.blur_px | 1
        grey = cv2.GaussianBlur(grey, (k, k), 0)
    _t, bright = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    dark = params.polarity == "dark" or (params.polarity == "auto" and np.count_nonzero(bright) > bright.size / 2)
    return cv2.bitwise_not(bright) if dark else bright


def otsu_foreground(image_bgr: np.ndarray, params: SfraParams = SfraParams()) -> np.ndarray:
    """Binary foreground (uint8 0/255) by Otsu's threshold of the params' channel."""
    return _foreground(image_bgr, to_hsv(image_bgr), params)


def _borders(foreground: np.ndarray, params: SfraParams) -> list[np.ndarray]:
    contours, _h = cv2.findContours(foreground, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    shape = foreground.shape
    return [c for c in contours if params.min_area <= cv2.contourArea(c) <= params.max_area
            and not (params.drop_border and touches_border(cv2.boundingRect(c), shape))]


def _candidates(image_bgr: np.ndarray, hsv: np.ndarray, params: SfraParams,
                colours: Iterable[ColourClass] | None) -> list[np.ndarray]:
    foreground = _foreground(image_bgr, hsv, params)
    if colours is None:
        return _borders(foreground, params)
    unique = {c.name: c for c in colours}.values()
    return [c for colour in unique for c in _borders(foreground & colour_mask(hsv, colour), params)]


def otsu_contours(image_bgr: np.ndarray, params: SfraParams = SfraParams()) -> list[np.ndarray]:
    """Outer borders of the Otsu foreground whose area is within the params' bounds."""
    return _candidates(image_bgr, to_hsv(image_bgr), params, None)


def colour_candidate_contours(image_bgr: np.ndarray, colours: Iterable[ColourClass],
                              params: SfraParams = SfraParams()) -> list[np.ndarray]:
    """Outer borders of the Otsu foreground within each colour class's candidate region."""
    return _candidates(image_bgr, to_hsv(image_bgr), params, colours)


def _mean_colour(image_bgr: np.ndarray, inside: np.ndarray,
                 bbox: tuple[int, int, int, int]) -> tuple[float, float, float] | None:
    x, y, w, h = bbox
    if not inside.any():
        return None
    mean_bgr = image_bgr[y:y + h, x:x + w][inside].mean(axis=0)
    pixel = np.clip(np.round(mean_bgr), 0, 255).astype(np.uint8).reshape(1, 1, 3)
    hsv = cv2.cvtColor(pixel, cv2.COLOR_BGR2HSV)[0, 0]
    return (float(hsv[0]), float(hsv[1]), float(hsv[2]))


def mean_colour_hsv(image_bgr: np.ndarray, contour: np.ndarray) -> tuple[float, float, float] | None:
    """Eq. 12's colour set Q: the mean (B, G, R) of the contour's pixels, converted to HSV."""
    bbox = tuple(int(v) for v in cv2.boundingRect(contour))
    return _mean_colour(image_bgr, fill_contour(contour, bbox), bbox)  # type: ignore[arg-type]


def _hue_gap(hue: float, lo: float, hi: float) -> float:
    """Circular distance [OpenCV hue units] from `hue` to the interval [lo, hi] (0 inside)."""
    if lo <= hue <= hi:
        return 0.0
    return min(min(abs(hue - lo), 180.0 - abs(hue - lo)), min(abs(hue - hi), 180.0 - abs(hue - hi)))


def colour_matches(hsv: tuple[float, float, float], colour: ColourClass, params: SfraParams = SfraParams()) -> bool:
    """Eq. 12's test: saturated and bright enough, hue within the tolerance of one of the class's ranges."""
    h, s, v = hsv
    if s < params.min_saturation or v < params.min_value:
        return False
    return any(_hue_gap(h, lo[0], hi[0]) <= params.hue_tolerance for lo, hi in colour.ranges)


def closest_colour(hsv: tuple[float, float, float], classes: tuple[ColourClass, ...] = DEFAULT_COLOURS,
                   params: SfraParams = SfraParams()) -> str | None:
    """The first colour class the mean colour matches, or None."""
    return next((c.name for c in classes if colour_matches(hsv, c, params)), None)


_Scored = tuple[np.ndarray, str, float, tuple[float, float], float, np.ndarray, tuple[int, int, int, int]]


def _classify(image_bgr: np.ndarray, classifier: ShapeClassifier, params: SfraParams,
              colours: Iterable[ColourClass] | None = None) -> list[_Scored]:
    """(contour, label, score, centroid, area, filled region, bbox) of each candidate contour."""
    hsv = to_hsv(image_bgr)  # the frame's only BGR -> HSV conversion
    contours = _candidates(image_bgr, hsv, params, colours)
    if not contours:
        return []
    scored = classifier.predict_scored(np.array([shape_features(c, hsv) for c in contours]))
    out = []
    for contour, (label, score) in zip(contours, scored, strict=True):
        bbox = tuple(int(v) for v in cv2.boundingRect(contour))
        region = fill_contour(contour, bbox)  # type: ignore[arg-type]
        centroid = region_centroid(region, bbox)  # type: ignore[arg-type]
        if centroid is not None:
            out.append((contour, label, score, centroid, float(np.count_nonzero(region)), region, bbox))
    return out  # type: ignore[return-value]


def svm_fra(image_bgr: np.ndarray, classifier: ShapeClassifier,
            params: SfraParams = SfraParams()) -> list[SfraDetection]:
    """Pan's SVM-FRA: every Otsu contour, labelled by the SVM, no colour verification."""
    return [SfraDetection(label, None, centroid, contour, area, score)
            for contour, label, score, centroid, area, _r, _b in _classify(image_bgr, classifier, params)]


def sfra(image_bgr: np.ndarray, classifier: ShapeClassifier,
         expected: Mapping[str, ColourClass] | None = None, params: SfraParams = SfraParams()) -> list[SfraDetection]:
    """Pan's S-FRA: SVM-FRA detections kept only when their mean colour is the label's expected colour."""
    expected = PAN_EXPECTED_COLOURS if expected is None else expected
    kept = []
    colours = expected.values() if params.split_by_colour else None
    for contour, label, score, centroid, area, region, bbox in _classify(image_bgr, classifier, params, colours):
        colour = expected.get(label)
        hsv = _mean_colour(image_bgr, region, bbox)
        if colour is None or hsv is None or not colour_matches(hsv, colour, params):
            continue
        kept.append(SfraDetection(label, colour.name, centroid, contour, area, score))
    return kept


def precision(true_positives: int, false_positives: int) -> float:
    """P = TP / (TP + FP) (Pan's Fig. 11); 1.0 when nothing was detected."""
    total = true_positives + false_positives
    return 1.0 if total == 0 else true_positives / total


__all__ = ["PAN_EXPECTED_COLOURS", "SfraDetection", "SfraParams", "closest_colour", "colour_candidate_contours",
           "colour_matches",
           "mean_colour_hsv", "otsu_contours", "otsu_foreground", "precision", "sfra", "svm_fra", "threshold_channel"]
