"""HSV colour segmentation (Tsai et al. 2015, Section II-B): one binary mask per colour class.

Hue is OpenCV's 0-179 scale, saturation and value 0-255. Red straddles hue 0, so its class
has two ranges whose masks are OR-ed. Each mask is cleaned by a morphological opening
(removes specks) then a closing (fills pinholes); kernel sizes are in pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

HSV = tuple[int, int, int]


@dataclass(frozen=True)
class ColourClass:
    """A named colour: the union of inclusive HSV boxes `ranges` [(lo, hi), ...]."""

    name: str
    ranges: tuple[tuple[HSV, HSV], ...]

    def __post_init__(self) -> None:
        if not self.ranges:
            raise ValueError(f"colour class {self.name!r} has no HSV range")
        object.__setattr__(self, "ranges", tuple((tuple(lo), tuple(hi)) for lo, hi in self.ranges))

    def hue_centre(self) -> float:
        """Circular mean hue of the ranges' centres [OpenCV hue units, 0-180)."""
        angles = [np.pi * (lo[0] + hi[0]) / 180.0 for lo, hi in self.ranges]
        weights = [hi[0] - lo[0] + 1 for lo, hi in self.ranges]
        s = float(np.dot(weights, np.sin(angles)))
        c = float(np.dot(weights, np.cos(angles)))
        return float(np.degrees(np.arctan2(s, c)) / 2.0 % 180.0)


# Hue bands sit around the work cell's paints (red 0, yellow 27, green 65, blue 109) and leave
# its clutter paints outside: orange (hue 14), cyan (92), purple (144).
RED = ColourClass("red", (((0, 90, 50), (7, 255, 255)), ((172, 90, 50), (179, 255, 255))))
YELLOW = ColourClass("yellow", (((21, 90, 50), (33, 255, 255)),))
GREEN = ColourClass("green", (((45, 90, 40), (82, 255, 255)),))
BLUE = ColourClass("blue", (((100, 90, 40), (125, 255, 255)),))
DEFAULT_COLOURS: tuple[ColourClass, ...] = (RED, GREEN, BLUE, YELLOW)


@dataclass(frozen=True)
class MorphologyParams:
    """Square structuring elements [px] of the opening and closing (0 or 1 disables a step)."""

    open_px: int = 3
    close_px: int = 5


def check_bgr(image_bgr: np.ndarray) -> np.ndarray:
    """`image_bgr` as an array if it is a non-empty BGR uint8 HxWx3 image, else ValueError (one line)."""
    arr = np.asarray(image_bgr)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8 or arr.size == 0:
        raise ValueError(f"expected a non-empty BGR uint8 HxWx3 image, got {arr.dtype} {arr.shape}")
    return arr


def to_hsv(image_bgr: np.ndarray) -> np.ndarray:
    """BGR uint8 image -> HSV uint8 (OpenCV scales: H 0-179, S and V 0-255)."""
    return cv2.cvtColor(check_bgr(image_bgr), cv2.COLOR_BGR2HSV)


def colour_mask(hsv: np.ndarray, colour: ColourClass, morphology: MorphologyParams = MorphologyParams()) -> np.ndarray:
    """Binary mask (uint8 0/255) of the pixels of `hsv` inside any of the class's ranges, cleaned."""
    mask = np.zeros(hsv.shape[:2], dtype=np.uint8)
    for lo, hi in colour.ranges:
        mask |= cv2.inRange(hsv, np.array(lo, dtype=np.uint8), np.array(hi, dtype=np.uint8))
    if morphology.open_px > 1:
        kernel = np.ones((morphology.open_px, morphology.open_px), np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    if morphology.close_px > 1:
        kernel = np.ones((morphology.close_px, morphology.close_px), np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    return mask


def segment_hsv(hsv: np.ndarray, classes: Sequence[ColourClass] = DEFAULT_COLOURS,
                morphology: MorphologyParams = MorphologyParams()) -> dict[str, np.ndarray]:
    """Per-colour binary masks (uint8 0/255, image-sized) of an HSV image (from `to_hsv`), keyed by class name."""
    return {c.name: colour_mask(hsv, c, morphology) for c in classes}


def segment(image_bgr: np.ndarray, classes: Sequence[ColourClass] = DEFAULT_COLOURS,
            morphology: MorphologyParams = MorphologyParams()) -> dict[str, np.ndarray]:
    """Per-colour binary masks (uint8 0/255, image-sized) of a BGR image, keyed by class name."""
    return segment_hsv(to_hsv(image_bgr), classes, morphology)
