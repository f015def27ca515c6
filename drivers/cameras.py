"""Real cameras: any OpenCV VideoCapture source (device index, video file path or stream URL).

Frames carry `time.monotonic()` (or the given clock) at grab. Errors name the camera and the cause.
`Frame` and the `Camera` protocol defined here are what the bench reads from every camera, real or
synthetic (hil/synthetic_camera.py wraps the rendered work cell in the same protocol).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import cv2
import numpy as np


@dataclass(frozen=True)
class Frame:
    """An image (H, W, 3) uint8 BGR, when it was taken [s, the camera's clock], its index from 0, and
    which camera took it."""

    image: np.ndarray
    stamp: float
    index: int
    source: str


@runtime_checkable
class Camera(Protocol):
    """Anything that hands out frames, one per `read()`."""

    def read(self) -> Frame:
        """The next frame; raises when the camera cannot deliver one."""
        ...



class CameraError(Exception):
    """A camera could not be opened or read: `camera <source>: <cause>`."""

    def __init__(self, source: int | str, cause: str) -> None:
        super().__init__(f"camera {source}: {cause}")
        self.source = source
        self.cause = cause


class VideoCaptureCamera:
    """A camera over `cv2.VideoCapture`; use as a context manager or call `release()`."""

    def __init__(self, source: int | str, *, clock: Callable[[], float] = time.monotonic,
                 api_preference: int = cv2.CAP_ANY) -> None:
        self.source = source
        self.clock = clock
        self._index = 0
        if isinstance(source, str) and "://" not in source and not os.path.exists(source):
            raise CameraError(source, "cannot open (no such file)")
        self._capture = cv2.VideoCapture(source, api_preference)
        if not self._capture.isOpened():
            self._capture.release()
            cause = "no such device" if isinstance(source, int) else "cannot decode or connect"
            raise CameraError(source, f"cannot open ({cause})")

    def read(self) -> Frame:
        """Grab, stamp and decode the next frame."""
        if self._capture is None:
            raise CameraError(self.source, "read after release")
        if not self._capture.grab():
            raise CameraError(self.source, "read failed (end of stream or device lost)")
        stamp = self.clock()
        ok, image = self._capture.retrieve()
        if not ok or image is None:
            raise CameraError(self.source, "read failed (cannot decode the frame)")
        frame = Frame(np.ascontiguousarray(image), stamp, self._index, str(self.source))
        self._index += 1
        return frame

    def release(self) -> None:
        """Close the device or file (idempotent)."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def __enter__(self) -> VideoCaptureCamera:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()
