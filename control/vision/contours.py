"""Blobs from binary masks: border following, area filter, centroid (Pan et al. 2018, eq. 11).

Contours come from `cv2.findContours`, which implements Suzuki and Abe's border following
(1985), the algorithm Pan et al. cite. With `holes=True` the two-level hierarchy
(RETR_CCOMP) also yields the inner borders of each mask component: a dark hole inside a
coloured box face (Tsai et al.'s round and square holes) becomes a blob of its own, with
`hole=True`. The centroid is eq. 11: the mean of the region's pixel coordinates, i.e. the
binary moments m10/m00, m01/m00 of the filled region (pixel centres at integer (u, v)).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from control.vision.segmentation import MaskWindow, square_kernel

_SQUARE5 = square_kernel(5)


@dataclass(frozen=True, eq=False)
class Blob:
    """One connected region of a colour mask.

    `contour` is OpenCV's (N, 1, 2) int32 border in image pixels, `area` the region's pixel
    count, `centroid` (u, v) [px], `bbox` (x, y, w, h) [px], `region` the filled region as a
    bool array of the bbox's size, `hole` True for an inner border (a hole in the mask).
    """

    colour: str
    contour: np.ndarray
    area: float
    centroid: tuple[float, float]
    bbox: tuple[int, int, int, int]
    region: np.ndarray
    hole: bool = False


def fill_contour(contour: np.ndarray, bbox: tuple[int, int, int, int]) -> np.ndarray:
    """The filled contour (border included) as a bool array of the bbox's size."""
    x, y, w, h = bbox
    roi = np.zeros((h, w), dtype=np.uint8)
    cv2.drawContours(roi, [contour], 0, 1, thickness=cv2.FILLED, offset=(-x, -y))
    return roi.view(bool)  # drawn as 1: the bool array (roi > 0) is, without another pass


def region_centroid(region: np.ndarray, bbox: tuple[int, int, int, int]) -> tuple[float, float] | None:
    """Eq. 11: mean (u, v) of the True pixels of `region` placed at `bbox`; None when empty."""
    m = cv2.moments(region.view(np.uint8) if region.dtype == bool else region.astype(np.uint8), binaryImage=True)
    if m["m00"] <= 0:
        return None
    return (bbox[0] + m["m10"] / m["m00"], bbox[1] + m["m01"] / m["m00"])


def touches_border(bbox: tuple[int, int, int, int], shape: tuple[int, ...]) -> bool:
    """True when the bbox (x, y, w, h) [px] reaches the edge of an image of `shape` (H, W, ...)."""
    x, y, w, h = bbox
    return x <= 0 or y <= 0 or x + w >= shape[1] or y + h >= shape[0]


def find_blobs(mask: np.ndarray, colour: str, min_area: float = 60.0, max_area: float = math.inf,
               holes: bool = True, drop_border: bool = False, origin: tuple[int, int] = (0, 0),
               image_shape: tuple[int, int] | None = None) -> list[Blob]:
    """Blobs of one binary mask whose pixel area is in [min_area, max_area] [px^2].

    Outer regions include their holes; a hole blob is the background pixels inside an inner
    border. `drop_border` discards blobs touching the image edge (cut-off objects). The mask may
    be a window of the image whose pixel [0, 0] is image pixel `origin` (x, y), in an image of
    `image_shape` (H, W; default the mask's own): the blobs are then in image pixels, exactly as
    `find_blobs` of the image-sized mask gives them when the image is 0 around the window.
    """
    # findContours takes any non-zero pixel as 1: a uint8 mask is already its own (mask > 0)
    binary = mask if mask.dtype == np.uint8 else (mask > 0).astype(np.uint8)
    shape = binary.shape if image_shape is None else image_shape
    ox, oy = origin
    mode = cv2.RETR_CCOMP if holes else cv2.RETR_EXTERNAL
    contours, hierarchy = cv2.findContours(binary, mode, cv2.CHAIN_APPROX_NONE, offset=(ox, oy))
    if hierarchy is None:
        return []
    blobs: list[Blob] = []
    for contour, (_next, _prev, _child, parent) in zip(contours, hierarchy[0], strict=True):
        is_hole = parent >= 0
        bbox = tuple(int(b) for b in cv2.boundingRect(contour))
        x, y, w, h = bbox
        if w * h < min_area:
            continue
        if drop_border and touches_border(bbox, shape):  # type: ignore[arg-type]
            continue
        region = fill_contour(contour, bbox)  # type: ignore[arg-type]
        if is_hole:  # the inner border runs on the mask's pixels: keep only the hole's own
            region &= binary[y - oy:y - oy + h, x - ox:x - ox + w] == 0
        area = float(np.count_nonzero(region))
        if not min_area <= area <= max_area:
            continue
        centroid = region_centroid(region, bbox)  # type: ignore[arg-type]
        if centroid is None:
            continue
        blobs.append(Blob(colour, contour, area, centroid, bbox, region, is_hole))  # type: ignore[arg-type]
    return blobs


def blobs_from_masks(masks: Mapping[str, np.ndarray], min_area: float = 60.0, max_area: float = math.inf,
                     holes: bool = True, drop_border: bool = False) -> list[Blob]:
    """`find_blobs` over every colour's mask, in the masks' order."""
    return [b for name, mask in masks.items()
            for b in find_blobs(mask, name, min_area, max_area, holes, drop_border)]


def blobs_from_windows(windows: Iterable[MaskWindow], min_area: float = 60.0, max_area: float = math.inf,
                       holes: bool = True, drop_border: bool = False) -> list[Blob]:
    """`find_blobs` over every colour's mask window (`segment_windows`), in image pixels, in the windows' order."""
    return [b for w in windows
            for b in find_blobs(w.mask, w.colour, min_area, max_area, holes, drop_border, w.origin, w.image_shape)]


def mean_colour(pixels: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Mean colour (float64, per channel) of the uint8 pixels where the uint8 mask `where` is non-zero.

    The exact integer sum divided by the count: what numpy's float64 mean of the same pixels gives
    (a float64 sum of integers is exact in any order), at a fraction of its cost on 3-channel rows.
    """
    sums = cv2.sumElems(cv2.bitwise_and(pixels, pixels, mask=where))
    return np.array(sums[:pixels.shape[2]], np.float64) / float(cv2.countNonZero(where))


def soft_region(image_bgr: np.ndarray, blob: Blob, pad: int = 4) -> tuple[np.ndarray, tuple[int, int]]:
    """The blob as a soft (anti-aliased) mask in [0, 1] from the image's colours, and its (x, y) offset.

    A thresholded region has hard staircase edges, which cannot encode an edge direction finer
    than about one pixel over the side's length; the rendered or optical image still holds the
    sub-pixel edge in its mixed pixels. Each pixel near the region is scored by where its colour
    lies between the background (a ring around the region) and the region's core colour, along
    the line joining them. A face bordered by two different backgrounds gets a slightly
    different 0.5 level on each border, which moves an edge but does not turn it. Falls back to
    the hard region when the two colours cannot be told apart.
    """
    x, y, w, h = blob.bbox
    height, width = image_bgr.shape[:2]
    x0, y0, x1, y1 = max(x - pad, 0), max(y - pad, 0), min(x + w + pad, width), min(y + h + pad, height)
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    inside[y - y0:y - y0 + h, x - x0:x - x0 + w] = blob.region
    near = cv2.dilate(inside, _SQUARE5)
    core = cv2.erode(inside, _SQUARE5)
    ring = cv2.subtract(cv2.dilate(inside, square_kernel(2 * pad + 1)), near)
    hard = inside.astype(np.float64)
    if not cv2.countNonZero(core) or not cv2.countNonZero(ring):
        return hard, (x0, y0)
    crop = np.ascontiguousarray(image_bgr[y0:y1, x0:x1])  # OpenCV's masked passes are faster on whole rows
    fg, bg = mean_colour(crop, core), mean_colour(crop, ring)
    direction = fg - bg
    norm2 = float(direction @ direction)
    if norm2 < 10.0 ** 2:  # under ~10 grey levels apart: no usable edge contrast
        return hard, (x0, y0)
    # pixel - bg per channel (IEEE subtraction, as numpy's broadcast gives it, without its 3-wide inner loop)
    offset = cv2.subtract(crop.astype(np.float64), (float(bg[0]), float(bg[1]), float(bg[2]), 0.0))
    alpha = (offset @ direction) / norm2
    np.clip(alpha, 0.0, 1.0, out=alpha)
    alpha[near == 0] = 0.0
    return alpha, (x0, y0)
