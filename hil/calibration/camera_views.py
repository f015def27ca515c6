"""Collecting a camera calibration's views from a stream of frames: find the board in each, keep the frames that
add coverage (hil/calibration/coverage.py), report each kept one as it comes, stop once the coverage is complete
and enough views are kept (or the frames run out)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from hil.calibration.board import Board, Detection
from hil.calibration.coverage import Coverage, board_tilt

#: a kept view's report: the coverage so far, the frame number and what the view added
Progress = Callable[[Coverage, int, str], None]


@dataclass
class Collected:
    """The kept views, their coverage, and how many frames were read and showed the board."""

    coverage: Coverage
    views: list[Detection] = field(default_factory=list)
    frames: int = 0
    seen: int = 0


def collect_views(frames: Iterable[np.ndarray], board: Board, size: tuple[int, int], matrix: np.ndarray,
                  dist: np.ndarray, *, min_views: int, enough_views: int, max_views: int = 120,
                  progress: Progress | None = None) -> Collected:
    """Read `frames` until the coverage lacks nothing and `enough_views` are kept (or the frames end).

    `matrix`, `dist`: the camera's intrinsics so far (the bench file's), used only to judge each view's tilt.
    Past `max_views` kept views (the calibration's cost grows with them) only a view covering new image cells is
    kept.
    """
    out = Collected(Coverage(size))
    for image in frames:
        out.frames += 1
        found = board.detect(image)
        if found is None:
            continue
        out.seen += 1
        tilt = board_tilt(found, matrix, dist)
        gain = out.coverage.gain(found, tilt)
        if not gain or (out.coverage.views >= max_views and not gain.cells):
            continue
        out.coverage.add(found, tilt)
        out.views.append(found)
        if progress is not None:
            added = ", ".join(part for part in (f"+{gain.cells} cells" if gain.cells else "",
                                                "a new tilt" if gain.new_tilt else "") if part)
            progress(out.coverage, out.frames, f"{len(found.ids)} corners, tilt x {math.degrees(tilt[0]):+.0f} "
                                               f"y {math.degrees(tilt[1]):+.0f} deg: {added}")
        if out.coverage.views >= enough_views and out.coverage.missing(min_views) is None:
            break
    return out
