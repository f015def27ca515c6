"""Real cameras: any OpenCV VideoCapture source (device index, video file path or stream URL).

Frames carry `time.monotonic()` (or the given clock) at grab. Errors name the camera and the cause.
`Frame` and the `Camera` protocol defined here are what the bench reads from every camera, real or
synthetic (hil/synthetic_camera.py wraps the rendered work cell in the same protocol).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from drivers.errors import BenchFault
from drivers.pacing import Pacer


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


class GrabbedCamera(Camera, Protocol):
    """A camera a grabber thread reads (`LatestFrameCamera`): it has a source name and is released."""

    source: int | str

    def release(self) -> None:
        """Close the device."""
        ...


class CameraError(BenchFault):
    """A camera could not be opened or read: `camera <source>: <cause>`.

    With the bench's `name` for it, the fault's device is `camera/<name>` and its cause names the
    source (`camera <source>: <cause>`); without, the device is `camera <source>`.
    """

    def __init__(self, source: int | str, cause: str, name: str | None = None) -> None:
        message = f"camera {source}: {cause}"
        device, fault_cause = (f"camera/{name}", message) if name else (f"camera {source}", cause)
        super().__init__(device, fault_cause, message=message)
        self.source = source
        self.name = name
        self.reason = cause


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

    @property
    def frame_rate(self) -> float:
        """The source's nominal frame rate [Hz] (0.0 when it does not say)."""
        if self._capture is None:
            return 0.0
        fps = float(self._capture.get(cv2.CAP_PROP_FPS))
        return fps if math.isfinite(fps) and fps > 0 else 0.0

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


class LatestFrameCamera:
    """A real camera read by a grabber thread; `read()` hands out the newest frame without waiting.

    A control loop at 50-100 Hz must not block on a 30 fps camera, so the thread grabs
    continuously and keeps only the latest frame; how old that frame is stays visible in its
    stamp (the bench's stale-camera check uses it). A video file stands in for a camera: it is
    played at its own frame rate (`CAP_PROP_FPS`, else `fps`), not as fast as it decodes. When the
    grabber fails (device lost, end of the file) `read()` raises that `CameraError`. An emulated
    camera on the wall clock is read the same way (its renderer in the grabber thread, `pace_fps`).
    """

    def __init__(self, camera: GrabbedCamera, *, first_frame_timeout_s: float = 5.0,
                 pace_fps: float | None = None) -> None:
        self.camera = camera
        self.source = camera.source
        self.first_frame_timeout_s = first_frame_timeout_s
        self._pace = 1.0 / pace_fps if pace_fps else 0.0
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._error: CameraError | None = None
        self._stop = threading.Event()
        self.frames_grabbed = 0
        self._thread = threading.Thread(target=self._grab, name=f"camera {self.source}", daemon=True)
        self._thread.start()

    @classmethod
    def open(cls, source: int | str, *, clock: Callable[[], float] = time.monotonic,
             first_frame_timeout_s: float = 5.0, fps: float = 30.0) -> LatestFrameCamera:
        """Open `source` (device index, path or URL); a regular file is paced at its frame rate."""
        camera = VideoCaptureCamera(source, clock=clock)
        pace = None
        if isinstance(source, str) and os.path.isfile(source):
            pace = camera.frame_rate or fps
        return cls(camera, first_frame_timeout_s=first_frame_timeout_s, pace_fps=pace)

    def _grab(self) -> None:
        pacer = Pacer(self._pace, sleep=self._stop.wait) if self._pace else None
        while not self._stop.is_set():
            try:
                frame = self.camera.read()
            except CameraError as exc:
                with self._cond:
                    self._error = exc
                    self._cond.notify_all()
                return
            with self._cond:
                self._frame = frame
                self.frames_grabbed += 1
                self._cond.notify_all()
            if pacer is not None:
                pacer.wait()

    def read(self) -> Frame:
        """The newest frame (it may be one already handed out: check its stamp or index)."""
        deadline = time.monotonic() + self.first_frame_timeout_s
        with self._cond:
            while self._frame is None and self._error is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CameraError(self.source, f"no frame within {self.first_frame_timeout_s:g} s")
                self._cond.wait(left)
            if self._error is not None:
                raise self._error
            assert self._frame is not None
            return self._frame

    def release(self) -> None:
        """Stop the grabber and close the camera (idempotent).

        A grabber stuck inside a device read for more than 2 s keeps its capture: releasing it
        under a running read could crash OpenCV, and the daemon thread ends with the process.
        """
        self._stop.set()
        self._thread.join(timeout=2.0)
        if not self._thread.is_alive():
            self.camera.release()

    def __enter__(self) -> LatestFrameCamera:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()
