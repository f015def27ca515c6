"""HSV colour segmentation (Tsai et al. 2015, Section II-B): one binary mask per colour class.

Hue is OpenCV's 0-179 scale, saturation and value 0-255. Red straddles hue 0, so its class
has two ranges whose masks are OR-ed. Each mask is cleaned by a morphological opening
(removes specks) then a closing (fills pinholes); kernel sizes are in pixels.

`segment_windows` does it with few full-frame passes: one look-up per HSV channel marks, in one
bit per range, which ranges each pixel falls in (all ranges at once), and each colour's mask is
cut from that to the bounding region of its pixels, grown by the morphology's reach, where it is
cleaned. The result is pixel for pixel the full-frame `colour_mask` (outside the region both are 0).
One class alone (a tracked object's colour) takes its ranges' `cv2.inRange` masks instead of the
tables: the same pixels in fewer passes.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from control.vision.scratch import FrameScratch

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


def to_hsv(image_bgr: np.ndarray, scratch: FrameScratch | None = None) -> np.ndarray:
    """BGR uint8 image -> HSV uint8 (OpenCV scales: H 0-179, S and V 0-255); in `scratch` memory if given.

    With `scratch`, a window of a larger frame (rows not contiguous, the tracker's) is first copied into
    scratch memory: the conversion is per pixel, so it gives the same HSV, but `cvtColor` reads a window of
    a frame not yet in cache about twice as slowly as it reads one copy of it (measured: 68 us against
    13 + 26 us for a 150 x 150 window).
    """
    image = check_bgr(image_bgr)
    if scratch is None:
        return cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    if not image.flags.c_contiguous:
        copy = scratch.array("bgr", image.shape)
        np.copyto(copy, image)
        image = copy
    return cv2.cvtColor(image, cv2.COLOR_BGR2HSV, dst=scratch.array("hsv", image.shape))


def colour_mask(hsv: np.ndarray, colour: ColourClass, morphology: MorphologyParams = MorphologyParams()) -> np.ndarray:
    """Binary mask (uint8 0/255) of the pixels of `hsv` inside any of the class's ranges, cleaned."""
    mask = np.zeros(hsv.shape[:2], dtype=np.uint8)
    for lo, hi in colour.ranges:
        mask |= cv2.inRange(hsv, np.array(lo, dtype=np.uint8), np.array(hi, dtype=np.uint8))
    return clean_mask(mask, morphology)


def morphology_reach(morphology: MorphologyParams) -> int:
    """How far [px] the opening and closing can move a mask's edge or feel an image edge (an upper bound)."""
    return sum(2 * (k // 2) for k in (morphology.open_px, morphology.close_px) if k > 1)


@functools.lru_cache(maxsize=64)
def square_kernel(size: int) -> np.ndarray:
    """The size x size structuring element of ones (uint8), read-only and made once per size."""
    kernel = np.ones((size, size), np.uint8)
    kernel.setflags(write=False)
    return kernel


def clean_mask(mask: np.ndarray, morphology: MorphologyParams = MorphologyParams()) -> np.ndarray:
    """The opening then the closing of a binary mask (uint8 0/255)."""
    if morphology.open_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, square_kernel(morphology.open_px))
    if morphology.close_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, square_kernel(morphology.close_px))
    return mask


@dataclass(frozen=True, eq=False)
class MaskWindow:
    """One colour's cleaned mask (uint8 0/255) over part of the image: `mask[0, 0]` is image pixel `origin` (x, y).

    The image is 0 for that colour outside the window. `image_shape` (H, W) is the whole image's.
    """

    colour: str
    mask: np.ndarray
    origin: tuple[int, int]
    image_shape: tuple[int, int]


@dataclass(frozen=True)
class _RangeTable:
    """Per-channel look-up tables marking, in bit r of one byte, the pixels inside range r of a group of <= 8."""

    luts: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]
    #: per colour class, per group: the bits of its ranges
    bits: tuple[tuple[int, ...], ...]
    #: per colour class, per group: a look-up table from a pixel's bits to 255 (in one of its ranges) or 0
    masks: tuple[tuple[np.ndarray, ...], ...]


@functools.lru_cache(maxsize=32)
def _range_table(classes: tuple[ColourClass, ...]) -> _RangeTable:
    ranges = [(ci, lo, hi) for ci, c in enumerate(classes) for lo, hi in c.ranges]
    groups = [ranges[i:i + 8] for i in range(0, len(ranges), 8)]
    luts = []
    bits = [[0] * len(groups) for _ in classes]
    for g, group in enumerate(groups):
        tables = [np.zeros(256, np.uint8) for _ in range(3)]
        for r, (ci, lo, hi) in enumerate(group):
            bits[ci][g] |= 1 << r
            for ch in range(3):
                tables[ch][max(lo[ch], 0):max(hi[ch] + 1, 0)] |= np.uint8(1 << r)
        luts.append((tables[0], tables[1], tables[2]))
    values = np.arange(256)
    masks = tuple(tuple(np.where(values & b, 255, 0).astype(np.uint8) for b in per_group) for per_group in bits)
    return _RangeTable(tuple(luts), tuple(tuple(b) for b in bits), masks)


def _range_bits(hsv: np.ndarray, luts: tuple[np.ndarray, np.ndarray, np.ndarray], scratch: FrameScratch,
                group: int) -> np.ndarray:
    """Bit r set where a pixel of `hsv` is inside range r of one group of ranges (in `scratch` memory)."""
    shape = hsv.shape[:2]
    planes = [scratch.array(f"plane{group}.{ch}", shape) for ch in range(3)]
    cv2.split(hsv, planes)
    for plane, lut in zip(planes, luts, strict=True):
        cv2.LUT(plane, lut, dst=plane)
    cv2.bitwise_and(planes[0], planes[1], dst=planes[0])
    cv2.bitwise_and(planes[0], planes[2], dst=planes[0])
    return planes[0]


def _span(bits_along: np.ndarray, wanted: int) -> tuple[int, int] | None:
    """[first, last + 1) of the indices whose bits meet `wanted`, or None."""
    hit = (bits_along & wanted).nonzero()[0]  # np.flatnonzero of the 1-D bits, without its wrappers
    return (int(hit[0]), int(hit[-1]) + 1) if hit.size else None


def segment_windows(hsv: np.ndarray, classes: Sequence[ColourClass] = DEFAULT_COLOURS,
                    morphology: MorphologyParams = MorphologyParams(), origin: tuple[int, int] = (0, 0),
                    image_shape: tuple[int, int] | None = None,
                    scratch: FrameScratch | None = None) -> list[MaskWindow]:
    """Each colour's cleaned mask over the bounding region of its pixels, in the classes' order (none: no window).

    `hsv` is the image's HSV, or a window of it whose pixel [0, 0] is image pixel `origin` (then
    `image_shape` is the whole image's (H, W)); the masks are then those of that window alone.
    `scratch` holds the image-sized temporaries (see control/vision/scratch.py).
    """
    height, width = hsv.shape[:2]
    shape = (height, width) if image_shape is None else image_shape
    classes = tuple(classes)
    reach = morphology.open_px + 2 * morphology.close_px  # zero margin the cleaning needs (>= its reach)
    bounds = _byte_bounds(classes[0]) if len(classes) == 1 else None
    if bounds is not None:
        return _one_colour_window(hsv, classes[0].name, bounds, morphology, reach, origin, shape)
    table = _range_table(classes)
    scratch = scratch or FrameScratch()
    groups = [_range_bits(hsv, luts, scratch, g) for g, luts in enumerate(table.luts)]
    columns = [np.bitwise_or.reduce(g, axis=0) for g in groups]
    rows = [np.bitwise_or.reduce(g, axis=1) for g in groups]
    out = []
    for colour, wanted, luts in zip(classes, table.bits, table.masks, strict=True):
        xs = [s for col, w in zip(columns, wanted, strict=True) if w and (s := _span(col, w))]
        ys = [s for row, w in zip(rows, wanted, strict=True) if w and (s := _span(row, w))]
        if not xs:
            continue
        x0, x1 = max(min(s[0] for s in xs) - reach, 0), min(max(s[1] for s in xs) + reach, width)
        y0, y1 = max(min(s[0] for s in ys) - reach, 0), min(max(s[1] for s in ys) + reach, height)
        mask = None
        for g, w, lut in zip(groups, wanted, luts, strict=True):
            if w:
                hit = cv2.LUT(g[y0:y1, x0:x1], lut)
                mask = hit if mask is None else cv2.bitwise_or(mask, hit, dst=mask)
        assert mask is not None
        out.append(MaskWindow(colour.name, clean_mask(mask, morphology), (origin[0] + x0, origin[1] + y0), shape))
    return out


@functools.lru_cache(maxsize=32)
def _byte_bounds(colour: ColourClass) -> tuple[tuple[np.ndarray, np.ndarray], ...] | None:
    """The class's ranges as `cv2.inRange` bounds (uint8), or None if a bound is not a byte (an integer 0..255)."""
    if not all(isinstance(v, int | np.integer) and 0 <= v <= 255 for lo, hi in colour.ranges for v in (*lo, *hi)):
        return None
    return tuple((np.array(lo, np.uint8), np.array(hi, np.uint8)) for lo, hi in colour.ranges)


def _one_colour_window(hsv: np.ndarray, name: str, bounds: tuple[tuple[np.ndarray, np.ndarray], ...],
                       morphology: MorphologyParams, reach: int, origin: tuple[int, int],
                       shape: tuple[int, int]) -> list[MaskWindow]:
    """`segment_windows` of one colour class (a tracked object's): its ranges' `cv2.inRange` masks OR-ed, which
    is pixel for pixel what the look-up tables mark (a pixel is in a range when each channel is), cut to the
    same bounding region grown by the same reach and cleaned the same way; fewer passes than the tables."""
    mask = None
    for lo, hi in bounds:
        hit = cv2.inRange(hsv, lo, hi)
        mask = hit if mask is None else cv2.bitwise_or(mask, hit, dst=mask)
    assert mask is not None
    xs, ys = _span(np.bitwise_or.reduce(mask, axis=0), 255), _span(np.bitwise_or.reduce(mask, axis=1), 255)
    if xs is None or ys is None:
        return []
    height, width = mask.shape
    x0, x1 = max(xs[0] - reach, 0), min(xs[1] + reach, width)
    y0, y1 = max(ys[0] - reach, 0), min(ys[1] + reach, height)
    window = np.ascontiguousarray(mask[y0:y1, x0:x1])
    return [MaskWindow(name, clean_mask(window, morphology), (origin[0] + x0, origin[1] + y0), shape)]


def full_mask(window: MaskWindow) -> np.ndarray:
    """A window's mask pasted into an image-sized mask (uint8 0/255)."""
    out = np.zeros(window.image_shape, np.uint8)
    (x, y), (h, w) = window.origin, window.mask.shape
    out[y:y + h, x:x + w] = window.mask
    return out


def segment_hsv(hsv: np.ndarray, classes: Sequence[ColourClass] = DEFAULT_COLOURS,
                morphology: MorphologyParams = MorphologyParams()) -> dict[str, np.ndarray]:
    """Per-colour binary masks (uint8 0/255, image-sized) of an HSV image (from `to_hsv`), keyed by class name."""
    windows = {w.colour: w for w in segment_windows(hsv, classes, morphology)}
    empty = hsv.shape[:2]
    return {c.name: full_mask(windows[c.name]) if c.name in windows else np.zeros(empty, np.uint8) for c in classes}


def segment(image_bgr: np.ndarray, classes: Sequence[ColourClass] = DEFAULT_COLOURS,
            morphology: MorphologyParams = MorphologyParams()) -> dict[str, np.ndarray]:
    """Per-colour binary masks (uint8 0/255, image-sized) of a BGR image, keyed by class name."""
    return segment_hsv(to_hsv(image_bgr), classes, morphology)
