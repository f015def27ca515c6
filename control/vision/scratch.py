"""Work buffers a detector keeps from frame to frame.

A frame's image-sized temporaries (its HSV image, the H, S and V planes) are each about a
megabyte; allocated fresh every frame, the allocator hands them back to the system and takes
them anew, and the page faults of touching that fresh memory cost more than the passes that fill
it. A `FrameScratch` owned by a detector hands out the same memory every frame instead. What it
hands out is valid until the next request of the same name: one detector, one frame at a time.
"""

from __future__ import annotations

import math

import numpy as np


class FrameScratch:
    """Named, reusable uint8 buffers, grown on demand (never shrunk)."""

    def __init__(self) -> None:
        self._buffers: dict[str, np.ndarray] = {}

    def array(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A C-contiguous uint8 array of `shape`, with undefined contents (the same memory each call)."""
        size = math.prod(shape)
        buf = self._buffers.get(name)
        if buf is None or buf.size < size:
            buf = self._buffers[name] = np.empty(size, np.uint8)
        return buf[:size].reshape(shape)
