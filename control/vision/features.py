"""Rotation- and scale-invariant shape features of a contour, as one fixed-length vector.

Geometry (from the contour alone): circularity 4*pi*A/P^2, solidity A/A_hull, extents of
the minimum-area rectangle, enclosing circle and enclosing triangle, the rectangle's aspect
ratio, the vertex count of approxPolyDP at a tolerance relative to the perimeter, the
deepest convexity defect over sqrt(A), and log-scaled Hu moments 1-2. Appearance (from
the HSV image): the region's mean value and saturation, and its value contrast against a
surrounding ring, which tells a dark hole in a coloured face from a solid coloured object;
plus the topological flag `inner` (the contour is a hole in its colour mask).

`FEATURE_VERSION` names this recipe; a trained model records it and refuses other versions.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from control.vision.contours import fill_contour, mean_colour
from control.vision.segmentation import square_kernel

FEATURE_VERSION = 1
FEATURE_NAMES: tuple[str, ...] = (
    "circularity", "solidity", "rect_extent", "rect_aspect", "circle_extent", "triangle_extent",
    "poly_vertices", "defect_depth", "hu1", "hu2",
    "value_inside", "saturation_inside", "value_contrast", "inner",
)
#: the contour-only features (Pan's SVM classifies contours; colour is S-FRA's separate check)
GEOMETRIC_FEATURE_NAMES: tuple[str, ...] = FEATURE_NAMES[:10]
#: approxPolyDP tolerance as a fraction of the perimeter
POLY_EPSILON = 0.03
_MAX_VERTICES = 12
_HU_FLOOR = 1e-6
_HU_CEILING = -np.log10(_HU_FLOOR)


def _log_hu(moments: dict[str, float]) -> np.ndarray:
    # Hu 3-7 vanish for the symmetric shapes here and their logs are pure pixel noise; the
    # floor keeps hu2 (zero for a circle or a square) from running off to the same noise
    hu = cv2.HuMoments(moments).ravel()[:2]
    return np.minimum(-np.log10(np.abs(hu) + _HU_FLOOR), _HU_CEILING)


def geometric_features(contour: np.ndarray) -> np.ndarray:
    """The 10 contour-only features (FEATURE_NAMES[:10]); contour in OpenCV (N, 1, 2) form.

    The convex hull is computed once, on the integer points (as the convexity defects need it), and the
    rectangle and triangle are fitted to it: `minAreaRect` and `minEnclosingTriangle` take the hull of
    whatever they are given first, and the hull of a hull is itself, so each gives what it gives for the
    whole contour (tests/test_vision_features.py checks it on random contours) for about a third of the work.
    """
    points = contour.reshape(-1, 1, 2)
    integral = points.dtype == np.int32
    pts = points.astype(np.float32)
    points = points if integral else points.astype(np.int32)
    area = max(float(cv2.contourArea(pts)), 1.0)
    perimeter = max(float(cv2.arcLength(pts, True)), 1.0)
    hull_idx = cv2.convexHull(points, returnPoints=False)
    hull = points[hull_idx.ravel()].astype(np.float32) if integral and hull_idx is not None else cv2.convexHull(pts)
    hull_area = max(float(cv2.contourArea(hull)), 1.0)
    (_c, (rw, rh), _a) = cv2.minAreaRect(hull if integral else pts)
    rect_area = max(rw * rh, 1.0)
    _centre, radius = cv2.minEnclosingCircle(pts)
    tri_area, _tri = cv2.minEnclosingTriangle(hull if integral else pts)
    vertices = len(cv2.approxPolyDP(pts, POLY_EPSILON * perimeter, True))
    depth = 0.0
    if hull_idx is not None and len(hull_idx) > 3:
        hull_idx = np.sort(hull_idx.ravel())[:, None]
        try:
            defects = cv2.convexityDefects(points, hull_idx)
        except cv2.error:
            defects = None
        if defects is not None and len(defects):
            depth = float(defects.reshape(-1, 4)[:, 3].max()) / 256.0
    return np.array([
        min(4.0 * math.pi * area / perimeter**2, 1.5),
        area / hull_area,
        area / rect_area,
        min(rw, rh) / max(rw, rh, 1.0),
        area / max(math.pi * radius**2, 1.0),
        area / max(float(tri_area), 1.0),
        min(vertices, _MAX_VERTICES) / _MAX_VERTICES,
        depth / math.sqrt(area),
        *_log_hu(cv2.moments(pts)),
    ])


def appearance_ring(width: int, height: int) -> int:
    """Width [px] of the ring around a region of that bounding box that `appearance_features` reads."""
    return max(3, round(0.15 * math.sqrt(max(width * height, 1))))


def appearance_features(contour: np.ndarray, hsv: np.ndarray, inner: bool = False,
                        origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The 4 appearance features (FEATURE_NAMES[10:]) of the contour's region in an HSV image.

    `hsv` may be a window of the image whose pixel [0, 0] is image pixel `origin` (x, y); the
    contour is in image pixels. The window must hold the region and its ring (`appearance_ring`)
    wherever the image does, for the features to be the whole image's.
    """
    ox, oy = origin
    height, width = hsv.shape[:2]
    x, y, w, h = cv2.boundingRect(contour)
    ring = appearance_ring(w, h)
    x0, y0 = max(x - ring, ox), max(y - ring, oy)
    x1, y1 = min(x + w + ring, ox + width), min(y + h + ring, oy + height)
    inside = fill_contour(contour, (x0, y0, x1 - x0, y1 - y0)).view(np.uint8)  # 0/1
    around = cv2.subtract(cv2.dilate(inside, square_kernel(2 * ring + 1)), inside)  # dilated, not inside (0/1)
    n_in = cv2.countNonZero(inside)
    if not n_in:
        return np.array([0.0, 0.0, 0.0, float(inner)])
    roi = np.ascontiguousarray(hsv[y0 - oy:y1 - oy, x0 - ox:x1 - ox])  # the masked passes run on whole rows
    _h, sat, value = mean_colour(roi, inside)  # numpy's means of the pixels, from exact sums
    value_in, sat_in = float(value) / 255.0, float(sat) / 255.0
    value_out = float(mean_colour(roi, around)[2]) / 255.0 if cv2.countNonZero(around) else value_in
    return np.array([value_in, sat_in, value_in - value_out, float(inner)])


def shape_features(contour: np.ndarray, hsv: np.ndarray, inner: bool = False,
                   origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The full feature vector (len(FEATURE_NAMES)) of a contour in an HSV image (or window, see
    `appearance_features`)."""
    return np.concatenate([geometric_features(contour), appearance_features(contour, hsv, inner, origin)])
