"""The contour features' shared convex hull (control/vision/features.py): `geometric_features` fits the rectangle
and the triangle to the contour's hull, and must give exactly what fitting them to the whole contour gives."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from control.vision.features import _MAX_VERTICES, POLY_EPSILON, _log_hu, geometric_features


def _whole_contour_features(contour: np.ndarray) -> np.ndarray:
    """The features with every fit on the whole contour (the formulas as first written)."""
    pts = contour.reshape(-1, 1, 2).astype(np.float32)
    area = max(float(cv2.contourArea(pts)), 1.0)
    perimeter = max(float(cv2.arcLength(pts, True)), 1.0)
    hull_area = max(float(cv2.contourArea(cv2.convexHull(pts))), 1.0)
    (_c, (rw, rh), _a) = cv2.minAreaRect(pts)
    _centre, radius = cv2.minEnclosingCircle(pts)
    tri_area, _tri = cv2.minEnclosingTriangle(pts)
    vertices = len(cv2.approxPolyDP(pts, POLY_EPSILON * perimeter, True))
    depth = 0.0
    points = contour.reshape(-1, 1, 2).astype(np.int32)
    hull_idx = cv2.convexHull(points, returnPoints=False)
    if hull_idx is not None and len(hull_idx) > 3:
        try:
            defects = cv2.convexityDefects(points, np.sort(hull_idx.ravel())[:, None])
        except cv2.error:
            defects = None
        if defects is not None and len(defects):
            depth = float(defects.reshape(-1, 4)[:, 3].max()) / 256.0
    return np.array([min(4.0 * math.pi * area / perimeter**2, 1.5), area / hull_area, area / max(rw * rh, 1.0),
                     min(rw, rh) / max(rw, rh, 1.0), area / max(math.pi * radius**2, 1.0),
                     area / max(float(tri_area), 1.0), min(vertices, _MAX_VERTICES) / _MAX_VERTICES,
                     depth / math.sqrt(area), *_log_hu(cv2.moments(pts))])


def _random_contours(n: int, seed: int = 0) -> list[np.ndarray]:
    """Outer contours of anti-aliased, noisy, thresholded polygons of 3-8 sides and 3-100 px radius."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        img = np.zeros((240, 320), np.uint8)
        k, r = int(rng.integers(3, 9)), rng.uniform(3, 100)
        centre, a0 = rng.uniform((110, 110), (210, 130)), rng.uniform(0, 2 * math.pi)
        angles = a0 + np.linspace(0, 2 * math.pi, k + 1)[:-1]
        pts = centre + r * np.c_[np.cos(angles), np.sin(angles) * rng.uniform(0.6, 1)] + rng.normal(0, r / 20, (k, 2))
        cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
        contours, _ = cv2.findContours((img > rng.integers(60, 200)).astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_NONE)
        out += [max(contours, key=len)] if contours else []
    return out


def test_the_hull_fits_give_exactly_the_whole_contour_fits() -> None:
    for contour in _random_contours(400):
        assert contour.dtype == np.int32
        np.testing.assert_array_equal(geometric_features(contour), _whole_contour_features(contour))


@pytest.mark.parametrize("points", [[[5, 5]], [[5, 5], [9, 5]], [[0, 0], [4, 0], [8, 0]]])
def test_degenerate_contours_give_the_same_features(points: list[list[int]]) -> None:
    contour = np.array(points, np.int32).reshape(-1, 1, 2)
    np.testing.assert_array_equal(geometric_features(contour), _whole_contour_features(contour))


def test_a_contour_of_other_integers_or_floats_is_fitted_as_before() -> None:
    for contour in _random_contours(20, seed=1):
        for other in (contour.astype(np.int64), contour.astype(np.float32) + 0.25):
            np.testing.assert_array_equal(geometric_features(other), _whole_contour_features(other))
