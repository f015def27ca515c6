"""Synthetic cameras: the rendered work cell behind the same `Camera` interface as real ones.

It lives in hil/ because it joins a sim_backends renderer to the drivers' camera protocol.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from drivers.cameras import Frame
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import WorkCell
from sim_backends.workcell.render import RenderCache, RenderParams, render


class SyntheticCamera:
    """Frames from `renderer()` stamped with `clock()` (the bench's simulated time, say)."""

    def __init__(self, renderer: Callable[[], np.ndarray], clock: Callable[[], float],
                 source: str = "synthetic") -> None:
        self.renderer = renderer
        self.clock = clock
        self.source = source
        self._index = 0

    @classmethod
    def of_workcell(cls, workcell: Callable[[], WorkCell], pose: Callable[[], np.ndarray], clock: Callable[[], float],
                    camera: PinholeCamera | None = None, params: RenderParams | None = None,
                    seed: int = 0, source: str = "synthetic") -> SyntheticCamera:
        """A camera rendering `workcell()` from `pose()` (world_from_camera, 4x4) at every read, with a
        `RenderCache` of its own (what stands still between its frames is not painted again)."""
        rng = np.random.default_rng(seed)
        cache = RenderCache()
        return cls(lambda: render(workcell(), pose(), camera, params=params, rng=rng, cache=cache), clock, source)

    def read(self) -> Frame:
        """Render and stamp the next frame."""
        stamp = self.clock()
        frame = Frame(self.renderer(), stamp, self._index, self.source)
        self._index += 1
        return frame
