"""A camera's intrinsics from the board views the coverage rule kept: `cv2.calibrateCameraExtended`, its RMS
reprojection error and per-parameter standard deviations, and the checks that refuse a poorly conditioned result.

Only k1 and k2 are estimated (`CALIB_ZERO_TANGENT_DIST | CALIB_FIX_K3`): the bench's camera model (and so its
bench file) has no tangential distortion and no k3, so what is written is what the bench can use.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from hil.calibration.board import Detection

#: OpenCV's calibration flags for the bench's camera model (radial k1, k2 only)
FLAGS = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
#: the parameters reported, in `stdDeviationsIntrinsics` order (fx, fy, cx, cy, k1, k2, p1, p2, k3, ...)
PARAMETERS = ("fx", "fy", "cx", "cy", "k1", "k2")
#: the largest RMS reprojection error accepted [px] and the largest standard deviation of fx, fy, cx, cy
#: accepted as a fraction of the value
MAX_RMS_PX, MAX_RELATIVE_STD = 1.0, 0.01


@dataclass(frozen=True)
class Intrinsics:
    """A calibration's result: intrinsics [px], distortion (k1, k2, p1, p2, k3), the standard deviation of each of
    `PARAMETERS`, the RMS reprojection error [px], and how many views and corners it used."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]
    std: dict[str, float]
    rms: float
    views: int
    corners: int

    @property
    def values(self) -> dict[str, float]:
        """Each of `PARAMETERS` by name."""
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "k1": self.distortion[0],
                "k2": self.distortion[1]}

    def lines(self) -> list[str]:
        """The result as printed: each parameter with its standard deviation, then the RMS error."""
        out = []
        for name, value in self.values.items():
            unit, digits = (" px", 2) if name in ("fx", "fy", "cx", "cy") else ("", 4)
            out.append(f"{name} {value:.{digits}f} ± {self.std[name]:.{digits}f}{unit}")
        out.append(f"RMS reprojection error {self.rms:.3f} px ({self.views} views, {self.corners} corners)")
        return out


def calibrate(views: Sequence[Detection], image_size: tuple[int, int]) -> Intrinsics:
    """Calibrate from the board views (at least 3) of an image of `image_size` (width, height) [px]."""
    objects = [v.object_points.astype(np.float32).reshape(-1, 1, 3) for v in views]
    images = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, matrix, dist, _, _, std, _, _ = cv2.calibrateCameraExtended(objects, images, image_size, None, None,
                                                                     flags=FLAGS, criteria=criteria)
    d = np.asarray(dist, dtype=float).ravel()
    k = (float(d[0]), float(d[1]), 0.0, 0.0, 0.0)
    s = np.asarray(std, dtype=float).ravel()
    return Intrinsics(float(matrix[0, 0]), float(matrix[1, 1]), float(matrix[0, 2]), float(matrix[1, 2]), k,
                      {name: float(s[i]) for i, name in enumerate(PARAMETERS)}, float(rms), len(views),
                      sum(len(v.ids) for v in views))


def refusal(result: Intrinsics, max_rms: float = MAX_RMS_PX, max_relative_std: float = MAX_RELATIVE_STD) -> str | None:
    """Why a result is not good enough to write, as a sentence; None when it is."""
    if not np.isfinite(result.rms) or result.rms > max_rms:
        return (f"the RMS reprojection error is {result.rms:.2f} px, above {max_rms:g} px: the corners do not fit one "
                "camera model (a blurred or bent board, or frames from a moving board)")
    for name in ("fx", "fy", "cx", "cy"):
        value, std = result.values[name], result.std[name]
        if not np.isfinite(std) or std > max_relative_std * abs(value):
            return (f"{name} is {value:.1f} ± {std:.1f} px, more than {100 * max_relative_std:g} % uncertain: "
                    "add views with the board tilted more steeply and nearer the image's edges")
    return None
