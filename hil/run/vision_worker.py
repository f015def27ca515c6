"""Vision off the control thread on the wall clock: the newest frame in, the newest measurement out.

On the real-time clock a detection (a few ms) must never delay a control period. `VisionWorker`
runs the detector in its own thread on the gripper camera's newest frame, for the object the loop
asks for (`want`), and keeps only the newest `Measurement`; the loop takes it without waiting
(`latest`) and re-expresses it at the pose its next command starts from, as it does any frame
(latency compensation, control/vision/latency.py), so a measurement one or two periods old is still
used where the object is now. A camera failure in the worker is raised to the loop by `latest`.

The lockstep clock keeps vision in the period (the loop calls the detector itself): a seeded run
stays the same run.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from control.vision.pipeline import Detection
from drivers.cameras import Camera, Frame

Target = tuple[str, str]
"""What to look for: (colour, label)."""

IDLE_WAIT_S = 0.001
"""How long the worker waits [s] before looking again when the camera has no new frame."""


class TargetDetector(Protocol):
    """Detections of one colour and label in a frame; `reset` forgets what was tracked (a new object)."""

    def detect(self, image: np.ndarray, colour: str, label: str) -> list[Detection]:
        """The detections of `colour` and `label` in `image` (BGR)."""
        ...

    def reset(self) -> None:
        """Forget the track: the next detection searches the whole frame."""
        ...


@dataclass(frozen=True)
class Measurement:
    """One detection run: the frame it ran on, what it looked for, what it found, and its sequence number."""

    frame: Frame
    target: Target
    detections: tuple[Detection, ...]
    seq: int


class VisionWorker:
    """A detector thread on a camera; `want` what to look for, take the `latest` measurement of it."""

    def __init__(self, camera: Camera, detector: TargetDetector, name: str = "gripper") -> None:
        self.camera, self.detector, self.name = camera, detector, name
        self._cond = threading.Condition()
        self._target: Target | None = None
        self._generation = 0  # counts target changes: a new one (even the same target again) resets the track
        self._latest: Measurement | None = None
        self._error: BaseException | None = None
        self._stop = False
        self.detections_run = 0
        self._thread = threading.Thread(target=self._work, name=f"vision {name}", daemon=True)

    def start(self) -> VisionWorker:
        """Start the thread; returns self."""
        self._thread.start()
        return self

    def want(self, target: Target | None) -> None:
        """Look for `target` from now on (None: idle). A new target drops the old one's measurement."""
        with self._cond:
            if target != self._target:
                self._target = target
                self._generation += 1
                self._latest = None
                self._cond.notify_all()

    def latest(self) -> Measurement | None:
        """The newest measurement of the wanted target (None before the first); a camera or detector
        failure in the worker is raised here."""
        with self._cond:
            if self._error is not None:
                raise self._error
            return self._latest

    def close(self) -> None:
        """Stop the thread (it finishes the detection in progress)."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _work(self) -> None:
        last_index, tracked = -1, -1
        while True:
            with self._cond:
                while not self._stop and self._target is None:
                    self._cond.wait()
                if self._stop:
                    return
                target, generation = self._target, self._generation
            assert target is not None
            try:
                frame = self.camera.read()
                if generation != tracked:
                    self.detector.reset()
                    tracked, last_index = generation, -1
                if frame.index == last_index:
                    with self._cond:
                        self._cond.wait(IDLE_WAIT_S)
                    continue
                found = tuple(self.detector.detect(frame.image, *target))
            except Exception as exc:  # a lost camera, a detector bug: the loop stops on it
                with self._cond:
                    self._error = exc
                return
            last_index = frame.index
            self.detections_run += 1
            with self._cond:
                if self._generation == generation:
                    seq = 0 if self._latest is None else self._latest.seq + 1
                    self._latest = Measurement(frame, target, found, seq)
