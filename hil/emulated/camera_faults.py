"""Camera faults on an emulated camera: a frozen frame, a black frame, a lost camera, a late frame.

`FaultyCamera` wraps a camera and, while a fault is on (`start(kind, duration_s)`, on the bench
clock), hands out what a failing camera would: `camera_frozen` the last good frame again, stamp and all (the bench's
stale-frame check catches it); `camera_black` an all-black image with a fresh stamp (the
supervisor's black-frame check); `camera_lost` no frame at all (a `CameraError`, as a grabber that
lost its device raises); `camera_late` the frame before the current one, with its older stamp (a
frame that took one read longer to arrive: latency compensation reprojects it, the stale check
bounds it).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from drivers.cameras import Camera, CameraError, Frame


class FaultyCamera:
    """A camera that can be made to fail for a while (on the clock `now`), or until `clear`."""

    def __init__(self, camera: Camera, name: str, now: Callable[[], float]) -> None:
        self.camera, self.name, self.now = camera, name, now
        self.kind: str | None = None
        self.until = math.inf
        self._last: Frame | None = None
        self.faulty_reads = 0

    def start(self, kind: str, duration_s: float) -> None:
        """Every read for `duration_s` from now (0: until `clear`) fails as `kind`."""
        self.kind, self.until = kind, self.now() + duration_s if duration_s > 0 else math.inf

    def clear(self) -> None:
        """Back to good frames."""
        self.kind, self.until = None, math.inf

    def read(self) -> Frame:
        """The wrapped camera's next frame, or what the fault makes of it."""
        if self.kind is not None and self.now() >= self.until:
            self.clear()
        kind = self.kind
        if kind is None:
            frame = self.camera.read()
            self._last = frame
            return frame
        self.faulty_reads += 1
        if kind == "camera_lost":
            raise CameraError(self.name, "no frame: the camera is gone (lost device)", self.name)
        if kind == "camera_frozen" and self._last is not None:
            return self._last
        frame = self.camera.read()
        if kind == "camera_black":
            return Frame(np.zeros_like(frame.image), frame.stamp, frame.index, frame.source)
        if kind == "camera_late":
            late, self._last = self._last or frame, frame
            return late
        self._last = frame
        return frame
