"""The per-frame detector (Tsai et al. 2015 Section II-B): segment, find blobs, classify, orient.

image (BGR) -> HSV colour masks -> blobs (outer regions and holes) -> shape features ->
SVM -> `Detection`s; a cube's detection is cut down to its top face (its brightest face, on
which its centroid and orientation are defined). A coloured region that carries a hole of its own colour (a box face
around a round or square hole) is a carrier, not an object: only its hole is classified.
Orientation is a hook: pass `orientation(blob, label, image) -> angle [rad] | None`, normally
`projection_orientation` (Tsai Section III, control/vision/orientation.py, on cubes and square
holes); without one, `Detection.angle` is None.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from control.vision.classifier import ShapeClassifier
from control.vision.contours import Blob, blobs_from_windows, region_centroid, soft_region
from control.vision.features import FEATURE_NAMES, shape_features
from control.vision.orientation import estimate_orientation_projection
from control.vision.scratch import FrameScratch
from control.vision.segmentation import (
    DEFAULT_COLOURS,
    ColourClass,
    MorphologyParams,
    segment_windows,
    square_kernel,
    to_hsv,
)

#: (blob, predicted label, the BGR frame) -> orientation [rad] in the image, or None when undefined (a sphere)
OrientationFn = Callable[[Blob, str, np.ndarray], float | None]


@dataclass(frozen=True)
class DetectorParams:
    """Colour classes, morphology and blob filters (areas in px^2) of the per-frame detector."""

    colours: tuple[ColourClass, ...] = DEFAULT_COLOURS
    morphology: MorphologyParams = field(default_factory=MorphologyParams)
    min_area: float = 80.0
    max_area: float = 0.25 * 640 * 480
    holes: bool = True
    drop_border: bool = True
    #: a hole at least this fraction of its outer region's area makes that region a carrier
    carrier_hole_fraction: float = 0.04
    #: a hole is kept only if its mean value (V) is at least this much (0-1 scale) below its rim's:
    #: a real hole is dark, a specular highlight or a label printed on an object is not
    hole_min_darkening: float = 0.15
    #: labels whose detection is refined to the brightest face (a cube's top, lit head-on; its
    #: sides are shaded darker): the region's V is split by Otsu when the two sides' mean values
    #: differ by at least top_face_contrast of the brighter's (else no side is in view)
    top_face_labels: tuple[str, ...] = ("cube",)
    top_face_contrast: float = 0.15


@dataclass(frozen=True, eq=False)
class Detection:
    """One classified object: label, colour name, centroid (u, v) [px], contour, area [px^2], angle [rad]."""

    label: str
    colour: str
    centroid: tuple[float, float]
    contour: np.ndarray
    area: float
    angle: float | None = None


def _inside(point: tuple[float, float], blob: Blob) -> bool:
    x, y, w, h = blob.bbox
    u, v = round(point[0]) - x, round(point[1]) - y
    return 0 <= u < w and 0 <= v < h and bool(blob.region[v, u])


#: the ring [px] around a hole whose value `_darkening` compares the hole's with
HOLE_RING_PX = 3


def _darkening(hole: Blob, hsv: np.ndarray, origin: tuple[int, int] = (0, 0)) -> float:
    """How much darker (V, 0-1) a hole's pixels are than the mask pixels just around it
    (`hsv` may be a window of the frame whose pixel [0, 0] is image pixel `origin`)."""
    x, y, w, h = hole.bbox
    ox, oy = origin
    pad = HOLE_RING_PX
    x0, y0 = max(x - pad, ox), max(y - pad, oy)
    x1, y1 = min(x + w + pad, ox + hsv.shape[1]), min(y + h + pad, oy + hsv.shape[0])
    inside = np.zeros((y1 - y0, x1 - x0), bool)
    inside[y - y0:y - y0 + h, x - x0:x - x0 + w] = hole.region
    ring = cv2.dilate(inside.astype(np.uint8), square_kernel(2 * pad + 1)).astype(bool) & ~inside
    value = hsv[y0 - oy:y1 - oy, x0 - ox:x1 - ox, 2]
    if not ring.any():
        return 0.0
    return float(value[ring].mean() - value[inside].mean()) / 255.0


def mask_blobs(hsv: np.ndarray, params: DetectorParams = DetectorParams(),
               colours: tuple[ColourClass, ...] | None = None, origin: tuple[int, int] = (0, 0),
               image_shape: tuple[int, int] | None = None, scratch: FrameScratch | None = None) -> list[Blob]:
    """Every blob of the colours' masks (default `params.colours`), before the hole and carrier rules.

    `hsv` is the frame's, or a window of it whose pixel [0, 0] is image pixel `origin` in a frame
    of `image_shape` (H, W); the blobs are in image pixels.
    """
    windows = segment_windows(hsv, params.colours if colours is None else colours, params.morphology, origin,
                              image_shape, scratch)
    return blobs_from_windows(windows, params.min_area, params.max_area, params.holes, params.drop_border)


def select_candidates(blobs: list[Blob], hsv: np.ndarray, params: DetectorParams = DetectorParams(),
                      origin: tuple[int, int] = (0, 0)) -> list[Blob]:
    """The blobs the detector classifies: holes darker than their rim, and regions that carry no hole
    of their own colour (`hsv` and `origin` as for `mask_blobs`)."""
    holes = [b for b in blobs if b.hole and _darkening(b, hsv, origin) >= params.hole_min_darkening]
    blobs = [b for b in blobs if not b.hole or b in holes]
    carriers = {id(o) for o in blobs if not o.hole for h in holes
                if h.colour == o.colour and h.area >= params.carrier_hole_fraction * o.area and _inside(h.centroid, o)}
    return [b for b in blobs if id(b) not in carriers]


def candidate_blobs(image_bgr: np.ndarray, params: DetectorParams = DetectorParams(),
                    scratch: FrameScratch | None = None) -> tuple[list[Blob], np.ndarray]:
    """The blobs the detector classifies (carriers removed), and the frame's HSV image (in `scratch` if given)."""
    hsv = to_hsv(image_bgr, scratch)
    return select_candidates(mask_blobs(hsv, params, scratch=scratch), hsv, params), hsv


def top_face(blob: Blob, hsv: np.ndarray, contrast: float = 0.15, origin: tuple[int, int] = (0, 0)) -> Blob | None:
    """The blob cut down to its brightest face, or None when it shows a single face.

    The region's value (V) is split by Otsu's threshold (the midpoint of a blurred edge between
    a lit face and a shaded one); the face is the largest connected part above it. `hsv` may be
    a window of the frame whose pixel [0, 0] is image pixel `origin` (holding the blob).
    """
    x, y, w, h = blob.bbox
    value = hsv[y - origin[1]:y - origin[1] + h, x - origin[0]:x - origin[0] + w, 2]
    inside = value[blob.region]
    if inside.size < 16:
        return None
    threshold, _t = cv2.threshold(inside.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    above = inside > threshold
    n_high = int(np.count_nonzero(above))
    n_low = inside.size - n_high
    if n_high == 0 or n_low == 0:
        return None
    # the means of the two sides: exact integer sums over their counts, which is what numpy's mean of
    # uint8 gives (its float64 sum of integers is exact), for one gather and two sums instead of five passes
    sum_high = cv2.sumElems(inside[above])[0]
    mean_high, mean_low = sum_high / n_high, (cv2.sumElems(inside)[0] - sum_high) / n_low
    if mean_high - mean_low < contrast * mean_high:
        return None
    bright = (blob.region & (value > threshold)).astype(np.uint8)
    face, contour = _largest_component(bright)
    if face is None:
        return None
    fx, fy, fw, fh = (int(v) for v in cv2.boundingRect(contour))
    region = face[fy:fy + fh, fx:fx + fw]
    centroid = region_centroid(region, (fx + x, fy + y, fw, fh))
    if centroid is None:
        return None
    return Blob(blob.colour, contour + np.array([x, y], np.int32), float(np.count_nonzero(region)), centroid,
                (fx + x, fy + y, fw, fh), region, blob.hole)


def _largest_component(mask: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """The largest 8-connected component of a 0/1 uint8 mask (bool) and its outer contour; (None, _) when empty.

    A mask of one component (the usual lit face) is that component, and its outer border is the one
    top-level contour of `RETR_CCOMP` (each 8-connected component has exactly one, a component in
    another's hole included): no labelling pass is needed. Otherwise the components are labelled and
    the largest (the first on ties) is traced on its own.
    """
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is not None:
        outer = [c for c, link in zip(contours, hierarchy[0], strict=True) if link[3] < 0]
        if len(outer) == 1:
            return mask.astype(bool), outer[0]
    count, components, stats, _c = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count < 2:
        return None, np.empty((0, 1, 2), np.int32)
    face = components == 1 + int(stats[1:, cv2.CC_STAT_AREA].argmax())
    traced, _h = cv2.findContours(face.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return face, traced[0]


def feature_matrix(blobs: list[Blob], hsv: np.ndarray, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """(len(blobs), len(FEATURE_NAMES)) features of the blobs in an HSV frame (or window at `origin`)."""
    if not blobs:
        return np.zeros((0, len(FEATURE_NAMES)))
    return np.array([shape_features(b.contour, hsv, b.hole, origin) for b in blobs])


def describe(blobs: list[Blob], hsv: np.ndarray, image_bgr: np.ndarray, classifier: ShapeClassifier,
             params: DetectorParams = DetectorParams(), orientation: OrientationFn | None = None,
             origin: tuple[int, int] = (0, 0),
             wanted: Callable[[Blob, str], bool] | None = None) -> list[tuple[Blob, Detection]]:
    """Classify candidate blobs (one SVM call for all), cut cubes to their top face and orient them.

    Returns (candidate blob, detection) pairs in the blobs' order; with `wanted`, only the pairs of
    the (blob, label)s it accepts are refined, oriented and returned. `image_bgr` is the whole
    frame (the orientation hook's), `hsv` the frame's HSV or a window of it at `origin`.
    """
    labels = classifier.predict(feature_matrix(blobs, hsv, origin))
    out = []
    for blob, label in zip(blobs, labels, strict=True):
        if wanted is not None and not wanted(blob, label):
            continue
        face = blob
        if label in params.top_face_labels:
            face = top_face(blob, hsv, params.top_face_contrast, origin) or blob
        angle = orientation(face, label, image_bgr) if orientation is not None else None
        if angle is not None and not math.isfinite(angle):
            angle = None
        out.append((blob, Detection(label, face.colour, face.centroid, face.contour, face.area, angle)))
    return out


def detect(image_bgr: np.ndarray, classifier: ShapeClassifier, params: DetectorParams = DetectorParams(),
           orientation: OrientationFn | None = None, scratch: FrameScratch | None = None) -> list[Detection]:
    """Detections of one BGR frame, in the order of the colour classes (`scratch`: reusable work buffers)."""
    blobs, hsv = candidate_blobs(image_bgr, params, scratch or FrameScratch())
    return [d for _blob, d in describe(blobs, hsv, image_bgr, classifier, params, orientation)]


#: the labels `projection_orientation` orients: square outlines, reported in [-45, 45] deg by eq. 5
SQUARE_LABELS: tuple[str, ...] = ("cube", "square_hole")


def projection_orientation(blob: Blob, label: str, image_bgr: np.ndarray | None = None) -> float | None:
    """The standard orientation hook: Tsai's projection method (eq. 5) on a cube's top face or a
    square hole [rad, Tsai Fig. 5: counter-clockwise, image y up]; None for round things.

    With the frame, it measures on the blob's soft mask (`soft_region`): on the thresholded region
    alone the minimum width is set by pixel-staircase corners, which leaves a dead band of about
    +-1 deg around the axis-aligned pose, exactly where the controller servos the angle to.
    """
    if label not in SQUARE_LABELS:
        return None
    try:
        if image_bgr is None:
            return estimate_orientation_projection(blob.region, "square").angle_rad
        soft, _offset = soft_region(image_bgr, blob)
        return estimate_orientation_projection(soft, "square").angle_rad
    except ValueError:  # a degenerate region (too thin to have a boundary)
        return None


@dataclass
class ShapeDetector:
    """`detect` bound to a classifier, parameters and an optional orientation hook."""

    classifier: ShapeClassifier
    params: DetectorParams = field(default_factory=DetectorParams)
    orientation: OrientationFn | None = None
    #: work buffers reused from frame to frame (so one detector serves one frame at a time)
    scratch: FrameScratch = field(default_factory=FrameScratch, repr=False, compare=False)

    def __call__(self, image_bgr: np.ndarray) -> list[Detection]:
        """Detections of one BGR frame."""
        return detect(image_bgr, self.classifier, self.params, self.orientation, self.scratch)
