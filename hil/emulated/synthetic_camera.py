"""Synthetic cameras: the rendered work cell behind the same `Camera` interface as real ones.

It lives in hil/ because it joins a sim_backends renderer to the drivers' camera protocol. A camera
given a `scene_key` renders only when the scene changed since its last frame (the pose it sees from,
the objects where they are): a second read of the same scene (the recording and the detector in one
period, or a period in which nothing moved) is the same image again with a fresh stamp, as a real
camera's latest frame is. The rendering noise is drawn once per rendered frame, so the frames of a
seeded run depend only on the scenes asked for.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable

import numpy as np

from drivers.cameras import Frame
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import WorkCell
from sim_backends.workcell.render import RenderCache, RenderParams, render


class SyntheticCamera:
    """Frames from `renderer()` stamped with `clock()` (the bench's simulated time, say)."""

    def __init__(self, renderer: Callable[[], np.ndarray], clock: Callable[[], float],
                 source: str = "synthetic", scene_key: Callable[[], Hashable] | None = None) -> None:
        self.renderer = renderer
        self.clock = clock
        self.source = source
        self.scene_key = scene_key
        self._index = 0
        self._last: tuple[Hashable, np.ndarray] | None = None
        self.rendered = 0
        """Frames actually rendered (the rest of the reads reused the scene's last frame)."""

    @classmethod
    def of_workcell(cls, workcell: Callable[[], WorkCell], pose: Callable[[], np.ndarray], clock: Callable[[], float],
                    camera: PinholeCamera | None = None, params: RenderParams | None = None,
                    seed: int = 0, source: str = "synthetic",
                    scene_key: Callable[[], Hashable] | None = None) -> SyntheticCamera:
        """A camera rendering `workcell()` from `pose()` (world_from_camera, 4x4) whenever `scene_key()`
        changed (without one: at every read), with a `RenderCache` of its own (what stands still between
        its frames is not painted again)."""
        rng = np.random.default_rng(seed)
        cache = RenderCache()
        return cls(lambda: render(workcell(), pose(), camera, params=params, rng=rng, cache=cache), clock, source,
                   scene_key)

    def release(self) -> None:
        """Nothing to release (a grabber thread around it calls this)."""

    def read(self) -> Frame:
        """Stamp the next frame: rendered, or the last one again when the scene has not changed."""
        stamp = self.clock()
        key = None if self.scene_key is None else self.scene_key()
        if key is not None and self._last is not None and self._last[0] == key:
            image = self._last[1]
        else:
            image = self.renderer()
            self.rendered += 1
            if key is not None:
                image.flags.writeable = False  # handed out again: no consumer may draw on it
                self._last = (key, image)
        frame = Frame(image, stamp, self._index, self.source)
        self._index += 1
        return frame
