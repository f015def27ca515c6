"""One tracked object's detections from a region of interest (ROI) around where it was last seen.

Between two vision periods an object moves a few pixels in the gripper camera, so the next frame
is searched only in a window around the last detection's blob: its bounding box grown by
`margin_px` (the motion allowed per call) and by the context the detector's stages read around
a blob. Only the tracked colour is segmented there, and only that window is converted to HSV.
When nothing of the colour and label is found in the window, the whole frame is searched (for
that colour only, which gives what the full-frame detector gives for it); when the track is lost
the result is [] and the next call searches the whole frame again.

Exactness: a candidate blob found in the window is the full frame's own (same contour, area,
centroid, features, label, top face and angle) when it lies clear of the window's edges that
are not image edges by the morphology's reach plus one pixel (the cleaned mask is the full
frame's beyond that reach), by the ring its appearance features read (`appearance_ring`) and by
a hole's rim (`HOLE_RING_PX`); its holes lie inside it, so whether it carries one is decided as
in the full frame. The orientation hook is given the whole frame and the blob in image pixels,
as in the full-frame detector. A candidate not clear of an edge may be cut by the window (and
would be mis-measured, or dropped as a carrier): the window is grown over it, by its own size,
a few times, else the whole frame is searched. A region the window shows with a hole of its
colour (a box face around its hole) is a carrier and is not classified even when the window
cuts it: it is never the tracked object (its hole is, when a hole is tracked). No randomness
and no clock: the same frames give the same detections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from control.vision.contours import Blob
from control.vision.features import appearance_ring
from control.vision.pipeline import (
    HOLE_RING_PX,
    Detection,
    ShapeDetector,
    describe,
    mask_blobs,
    select_candidates,
)
from control.vision.scratch import FrameScratch
from control.vision.segmentation import ColourClass, check_bgr, morphology_reach, to_hsv

#: (x0, y0, x1, y1) [px], half-open, in image pixels
Window = tuple[int, int, int, int]
Search = Literal["none", "roi", "full"]
#: a window grown past this fraction of the frame is the whole frame (cheaper than growing again)
WHOLE_FRAME_FRACTION = 0.5


@dataclass(frozen=True)
class _Track:
    """What the next call searches around: the tracked blob's box and its detection's centroid."""

    colour: str
    label: str
    bbox: tuple[int, int, int, int]
    centroid: tuple[float, float]


def _grown(bbox: tuple[int, int, int, int], by: int, shape: tuple[int, int]) -> Window:
    x, y, w, h = bbox
    return max(x - by, 0), max(y - by, 0), min(x + w + by, shape[1]), min(y + h + by, shape[0])


def _clear(bbox: tuple[int, int, int, int], margin: int, window: Window, shape: tuple[int, int]) -> bool:
    """Whether the box lies `margin` px inside every edge of the window that is not an image edge."""
    x, y, w, h = bbox
    x0, y0, x1, y1 = window
    return ((x0 == 0 or x - margin >= x0) and (y0 == 0 or y - margin >= y0)
            and (x1 == shape[1] or x + w + margin <= x1) and (y1 == shape[0] or y + h + margin <= y1))


class TrackedDetector:
    """A `ShapeDetector` following one object (a colour and a label) from frame to frame.

    `detect(image, colour, label)` returns that colour and label's detections in the window around
    the last one (full-image pixels), or the whole frame's when the window has none. `margin_px`
    is how far [px] the object's blob may move or grow between two calls. A search of the whole
    frame (no track yet) follows the detection nearest `anchor` (u, v) [px] (default: the image
    centre); a window search the one nearest the last. `reset()` starts a new object.
    """

    def __init__(self, detector: ShapeDetector, margin_px: int = 24, anchor: tuple[float, float] | None = None,
                 max_grow: int = 3) -> None:
        if margin_px < 0 or max_grow < 0:
            raise ValueError(f"margin_px and max_grow must be >= 0, got {margin_px}, {max_grow}")
        self.detector = detector
        self.margin_px = int(margin_px)
        self.anchor = anchor
        self.max_grow = int(max_grow)
        self._reach = morphology_reach(detector.params.morphology) + 1
        self._scratch = FrameScratch()
        self._track: _Track | None = None
        self._shape = (0, 0)
        self.last_search: Search = "none"
        #: the windows searched by the last call (the whole frame last when it fell back to it)
        self.last_windows: tuple[Window, ...] = ()

    def reset(self) -> None:
        """Forget the track: the next call searches the whole frame (a new object, a new task)."""
        self._track = None
        self.last_search = "none"
        self.last_windows = ()

    @property
    def window(self) -> Window | None:
        """The window the next call searches first (None: the whole frame)."""
        track = self._track
        if track is None:
            return None
        return self._window_for(track.bbox, self._shape)

    def detect(self, image_bgr: np.ndarray, colour: str, label: str) -> list[Detection]:
        """Detections of `colour` and `label` (full-image pixels): in the window when it has any, else the frame's."""
        image = check_bgr(image_bgr)
        self._shape = (image.shape[0], image.shape[1])
        colours = [c for c in self.detector.params.colours if c.name == colour]
        if not colours:
            known = ", ".join(c.name for c in self.detector.params.colours)
            raise ValueError(f"unknown colour {colour!r}; the detector's colours are {known}")
        track = self._track
        if track is not None and (track.colour, track.label) != (colour, label):
            track = None  # another object: no window of its own yet
        whole = (0, 0, self._shape[1], self._shape[0])
        windows: list[Window] = []
        found: list[tuple[Blob, Detection]] | None = None
        if track is not None:
            window: Window | None = self._window_for(track.bbox, self._shape)
            for _attempt in range(self.max_grow + 1):
                if window is None or window == whole:
                    break
                windows.append(window)
                found, window = self._search(image, window, colours[0], label)
            if found:
                self.last_search, self.last_windows = "roi", tuple(windows)
                self._follow(found, colour, label, track.centroid)
                return [d for _b, d in found]
        windows.append(whole)
        found, _again = self._search(image, whole, colours[0], label)
        assert found is not None
        self.last_search, self.last_windows = "full", tuple(windows)
        self._track = None
        if found:
            near = track.centroid if track is not None else self.anchor
            if near is None:
                near = ((self._shape[1] - 1) / 2.0, (self._shape[0] - 1) / 2.0)
            self._follow(found, colour, label, near)
        return [d for _b, d in found]

    def _window_for(self, bbox: tuple[int, int, int, int], shape: tuple[int, int]) -> Window:
        """The blob's box grown by the motion margin and by the context its stages read."""
        return _grown(bbox, self.margin_px + self._context(bbox, True), shape)

    def _context(self, bbox: tuple[int, int, int, int], hole: bool) -> int:
        """How far around a candidate blob [px] the detector's stages depend on the frame."""
        return max(self._reach, appearance_ring(bbox[2], bbox[3]), HOLE_RING_PX if hole else 0)

    def _search(self, image: np.ndarray, window: Window, colour: ColourClass, label: str
                ) -> tuple[list[tuple[Blob, Detection]] | None, Window | None]:
        """The window's (blob, detection)s of the label, or (None, a grown window) when a blob may be cut."""
        params = self.detector.params
        x0, y0, x1, y1 = window
        origin = (x0, y0)
        hsv = to_hsv(image[y0:y1, x0:x1], self._scratch)
        candidates = select_candidates(mask_blobs(hsv, params, (colour,), origin, self._shape, self._scratch), hsv,
                                       params, origin)
        cut = [b.bbox for b in candidates if not _clear(b.bbox, self._context(b.bbox, b.hole), window, self._shape)]
        if cut:
            grown = window
            for bbox in cut:  # a cut blob goes on past the edge: grow by its own size and the margins
                extra = _grown(bbox, max(bbox[2], bbox[3]) + self.margin_px + self._context(bbox, True), self._shape)
                grown = (min(grown[0], extra[0]), min(grown[1], extra[1]), max(grown[2], extra[2]),
                         max(grown[3], extra[3]))
            if (grown[2] - grown[0]) * (grown[3] - grown[1]) > WHOLE_FRAME_FRACTION * self._shape[0] * self._shape[1]:
                grown = (0, 0, self._shape[1], self._shape[0])
            return None, grown
        pairs = describe(candidates, hsv, image, self.detector.classifier, params, self.detector.orientation,
                         origin, wanted=lambda _blob, found: found == label)
        return pairs, None

    def _follow(self, found: list[tuple[Blob, Detection]], colour: str, label: str,
                near: tuple[float, float]) -> None:
        """Track the detection nearest `near`."""
        blob, det = min(found, key=lambda p: math.hypot(p[1].centroid[0] - near[0], p[1].centroid[1] - near[1]))
        self._track = _Track(colour, label, blob.bbox, det.centroid)
