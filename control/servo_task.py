"""One visual-servo task (Pan et al. 2018, eq. 1): bring N image feature points onto their desired pixels.

The bench builds one `ServoTask` per start pose: the feature points' labels in a fixed order, the
desired image s* (taken at the goal pose: "teach by showing"), each point's depth at the goal and
the plane the targets lie on (for a controller that estimates depth from the arm's pose). The
feature vector of a period is (N, 2) pixels in the same order; its error is s - s* (eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class ServoTask:
    """Servo from wherever the arm is until the mean feature error is under `tolerance_px`.

    `labels` name the N feature points in order; `desired` (N, 2) [px] is s*; `desired_depth`
    (N,) [m] each point's depth along the optical axis at the goal; `plane_z` [m] the world height
    of the plane the points lie on.
    """

    name: str
    labels: tuple[str, ...]
    desired: np.ndarray
    desired_depth: np.ndarray
    plane_z: float
    tolerance_px: float

    def __post_init__(self) -> None:
        n = len(self.labels)
        if self.desired.shape != (n, 2) or self.desired_depth.shape != (n,):
            raise ValueError(f"servo task {self.name!r}: {n} labels need desired (N, 2) and desired_depth (N,), "
                             f"got {self.desired.shape} and {self.desired_depth.shape}")
        if not (np.all(np.isfinite(self.desired)) and np.all(self.desired_depth > 0)):
            raise ValueError(f"servo task {self.name!r}: desired features must be finite and depths positive")

    @property
    def error_names(self) -> tuple[str, ...]:
        """The names of the 2N feature-error components: e_u_<label>, e_v_<label> per point."""
        return feature_error_names(self.labels)


def feature_error_names(labels: tuple[str, ...]) -> tuple[str, ...]:
    """e_u_<label>, e_v_<label> for each feature point, in order (the recorded and learned layout)."""
    return tuple(f"e_{axis}_{label}" for label in labels for axis in ("u", "v"))


def mean_feature_error(features: np.ndarray, desired: np.ndarray) -> float:
    """The mean over the points of |s_i - s*_i| [px] (the convergence measure of Pan's Figs. 16-17)."""
    return float(np.mean(np.hypot(*(features - desired).T)))
