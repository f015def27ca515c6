"""Classical image-based visual servoing of point features (Pan et al. 2018, eqs. 1-4).

The error is e = s - s* (eq. 1), s the N points' normalised coordinates stacked (x0, y0, x1, ...);
the camera twist that makes it decay exponentially, de/dt = -lambda e, is v = -lambda L^+ e
(eq. 4), L the interaction matrix (eq. 3, control/servo/interaction.py), L^+ its Moore-Penrose
pseudo-inverse. Like ViSP's vpServo, L may be taken at the current features (exact for the
current image; needs the current depths), at the desired ones (constant, so it is decomposed
once) or the mean of the two, and lambda may adapt to the error's size (vpAdaptiveGain).

One SVD per step gives L^+, the rank and the singular values; a rank below `min_rank` raises
SingularInteraction rather than commanding a twist along a direction the features do not see.
The depths are whatever the caller believes (constant, estimated or true): the law does not care.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from control.servo.interaction import InteractionWorkspace, normalised, point_interaction

__all__ = ["AdaptiveGain", "IbvsLaw", "IbvsOptions", "IbvsStep", "Interaction", "SingularInteraction"]

Interaction = Literal["current", "desired", "mean"]
_INTERACTIONS = ("current", "desired", "mean")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _field_error(owner: str, name: str, expected: str, got: object) -> ValueError:
    return ValueError(f"{owner}.{name}: expected {expected}, got {got!r}")


@dataclass(frozen=True)
class AdaptiveGain:
    """lambda(x) = (l0 - linf) exp(-slope0 x / (l0 - linf)) + linf, ViSP's adaptive gain.

    x is the infinity norm of the error (normalised image units): the gain is `gain_at_zero` (l0)
    [1/s] near convergence, where a high gain shortens the slow exponential tail, falls to
    `gain_at_infinity` (linf) for large errors, where a low gain keeps the first twists moderate,
    and starts from zero error with slope `slope_at_zero` (slope0). Needs l0 > linf > 0, slope0 > 0.
    """

    gain_at_zero: float
    gain_at_infinity: float
    slope_at_zero: float

    def __post_init__(self) -> None:
        if not (_is_number(self.gain_at_infinity) and self.gain_at_infinity > 0.0):
            raise _field_error("AdaptiveGain", "gain_at_infinity", "a finite number > 0 [1/s]", self.gain_at_infinity)
        if not (_is_number(self.gain_at_zero) and self.gain_at_zero > self.gain_at_infinity):
            raise _field_error("AdaptiveGain", "gain_at_zero",
                               f"a finite number > gain_at_infinity ({self.gain_at_infinity}) [1/s]", self.gain_at_zero)
        if not (_is_number(self.slope_at_zero) and self.slope_at_zero > 0.0):
            raise _field_error("AdaptiveGain", "slope_at_zero", "a finite number > 0", self.slope_at_zero)

    def __call__(self, error_inf_norm: float) -> float:
        """The gain [1/s] for an error of infinity norm `error_inf_norm`."""
        span = self.gain_at_zero - self.gain_at_infinity
        return span * math.exp(-self.slope_at_zero * error_inf_norm / span) + self.gain_at_infinity


@dataclass(frozen=True)
class IbvsOptions:
    """How IbvsLaw computes the twist.

    gain: lambda [1/s] > 0 (unused with `adaptive`). interaction: where L is evaluated,
    "current" L(s, Z), "desired" L(s*, Z*) or "mean" 0.5 (L(s, Z) + L(s*, Z*)).
    max_linear [m/s], max_angular [rad/s]: saturation (None: none) that scales the whole twist by
    one factor, so its direction is kept, until its largest linear and angular components are
    within the limits. rank_tolerance: singular values below it times the largest count as zero.
    min_rank: a rank below it is singular (6: every camera motion must be seen).
    """

    gain: float = 0.8
    interaction: Interaction = "current"
    adaptive: AdaptiveGain | None = None
    max_linear: float | None = None
    max_angular: float | None = None
    rank_tolerance: float = 1e-6
    min_rank: int = 6

    def __post_init__(self) -> None:
        if not (_is_number(self.gain) and self.gain > 0.0):
            raise _field_error("IbvsOptions", "gain", "a finite number > 0 [1/s]", self.gain)
        if self.interaction not in _INTERACTIONS:
            raise _field_error("IbvsOptions", "interaction", " | ".join(map(repr, _INTERACTIONS)), self.interaction)
        if self.adaptive is not None and not isinstance(self.adaptive, AdaptiveGain):
            raise _field_error("IbvsOptions", "adaptive", "an AdaptiveGain or None", self.adaptive)
        for name, unit in (("max_linear", "m/s"), ("max_angular", "rad/s")):
            value = getattr(self, name)
            if value is not None and not (_is_number(value) and value > 0.0):
                raise _field_error("IbvsOptions", name, f"None or a finite number > 0 [{unit}]", value)
        if not (_is_number(self.rank_tolerance) and 0.0 < self.rank_tolerance < 1.0):
            raise _field_error("IbvsOptions", "rank_tolerance", "a number in (0, 1)", self.rank_tolerance)
        if not (isinstance(self.min_rank, int) and not isinstance(self.min_rank, bool) and 1 <= self.min_rank <= 6):
            raise _field_error("IbvsOptions", "min_rank", "an integer in 1..6", self.min_rank)


class SingularInteraction(ValueError):
    """The interaction matrix has fewer independent rows than IbvsOptions.min_rank (one-line message)."""


def _singular_message(rank: int, min_rank: int, singular_values: list[float]) -> str:
    values = " ".join(f"{v:.1e}" for v in singular_values)
    return (f"interaction matrix rank {rank} < {min_rank} (singular values {values}): "
            "the features are collinear, coincide or are too few")


@dataclass(frozen=True, eq=False)
class IbvsStep:
    """One step of the law: the twist and what it was made from (fresh arrays, the caller's to keep).

    twist (6,) camera twist (vx, vy, vz, wx, wy, wz) [m/s, rad/s] in the camera frame; error (2N,)
    s - s* in normalised coordinates; error_px (2N,) the same in pixels; rank and singular_values
    (descending, min(2N, 6) of them) of the L that was inverted; gain [1/s] used; saturated: the
    twist was scaled down to the speed limits.
    """

    twist: np.ndarray
    error: np.ndarray
    error_px: np.ndarray
    rank: int
    singular_values: np.ndarray
    gain: float
    saturated: bool


def _camera_focal(camera_matrix: ArrayLike) -> np.ndarray:
    """(fx, fy) [px] of a checked intrinsic matrix."""
    k = np.asarray(camera_matrix, dtype=float)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise ValueError(f"camera_matrix: expected a finite 3x3 matrix [px], got shape {k.shape}")
    if not (k[0, 0] > 0.0 and k[1, 1] > 0.0 and k[0, 1] == 0.0 and np.array_equal(k[1:, 0], [0.0, 0.0])
            and np.array_equal(k[2, 1:], [0.0, 1.0])):
        raise ValueError(f"camera_matrix: expected [[fx 0 cx] [0 fy cy] [0 0 1]] with fx, fy > 0, got {k.tolist()}")
    return np.array([k[0, 0], k[1, 1]])


class IbvsLaw:
    """v = -lambda L^+ (s - s*) for N point features, with buffers made once for a fast step.

    camera_matrix: the 3x3 intrinsics K [px] (no skew) of undistorted pixels. desired_pixels
    (N, 2) and desired_depth ((N,) or scalar, [m]) are s* and Z*, used by L(s*) ("desired",
    "mean"). With "desired", L(s*) is decomposed here, so a degenerate s* raises
    SingularInteraction at construction.
    """

    def __init__(self, options: IbvsOptions, camera_matrix: ArrayLike, desired_pixels: ArrayLike,
                 desired_depth: ArrayLike) -> None:
        if not isinstance(options, IbvsOptions):
            raise ValueError(f"options: expected IbvsOptions, got {type(options).__name__}")
        self.options = options
        self._focal = _camera_focal(camera_matrix)
        desired = np.array(desired_pixels, dtype=float)
        if desired.ndim != 2 or desired.shape[1] != 2 or desired.shape[0] == 0 or not np.all(np.isfinite(desired)):
            raise ValueError(f"desired_pixels: expected a finite (N, 2) array [px], got {desired.tolist()}")
        desired.setflags(write=False)
        self.desired_pixels = desired
        self.n = n = desired.shape[0]
        self._shape = desired.shape
        self._desired_xy = normalised(desired, camera_matrix)
        self._desired_xy.setflags(write=False)
        desired_matrix = point_interaction(self._desired_xy, desired_depth)
        self._workspace = InteractionWorkspace(n)
        self._half_desired = 0.5 * desired_matrix
        self._fixed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if options.interaction == "desired":
            u, s, vt = np.linalg.svd(desired_matrix, full_matrices=False)
            s.setflags(write=False)
            self._fixed = (u, s, vt)
            self._rank(s.tolist())  # raises on a degenerate s*

    def _set_depth(self, depth: ArrayLike) -> None:
        """Validate the depths [m] and write 1/Z into the workspace."""
        if isinstance(depth, float | int) and not isinstance(depth, bool):
            if not 0.0 < depth < math.inf:
                raise ValueError(f"depth: expected finite depths > 0 [m], got {depth!r}")
            self._workspace.inverse_depth.fill(1.0 / depth)
            return
        d = np.asarray(depth, dtype=float)
        if d.shape == ():
            self._set_depth(float(d))
            return
        values = d.tolist() if d.shape == (self.n,) else None
        if values is None or not (min(values) > 0.0 and math.isfinite(sum(values))):
            raise ValueError(f"depth: expected a scalar or {self.n} finite depths > 0 [m], got {d.tolist()}")
        np.divide(1.0, d, out=self._workspace.inverse_depth)

    def _rank(self, singular_values: list[float]) -> int:
        """Rank by the relative tolerance; raises SingularInteraction below min_rank."""
        threshold = self.options.rank_tolerance * singular_values[0]
        if singular_values[-1] > threshold:
            rank = len(singular_values)
        else:
            rank = sum(1 for v in singular_values if v > threshold)
        if rank < self.options.min_rank:
            raise SingularInteraction(_singular_message(rank, self.options.min_rank, singular_values))
        return rank

    def step(self, pixels: ArrayLike, depth: ArrayLike) -> IbvsStep:
        """The camera twist for the current pixels (N, 2) [px] at depths (N,) or scalar [m].

        The depths are checked whatever the option; "desired" builds no L from them (it uses L(s*)).
        Raises SingularInteraction below min_rank and ValueError on non-finite input.
        """
        px = np.asarray(pixels, dtype=float)
        if px.shape != self._shape:
            raise ValueError(f"pixels: expected shape {self._shape}, got {px.shape}")
        opts, ws = self.options, self._workspace
        error_px = np.subtract(px, self.desired_pixels)
        error = np.divide(error_px, self._focal)  # s - s* = (u - u*) / f, no cancellation through cx
        error_list = error.ravel().tolist()
        if not math.isfinite(sum(error_list)):
            raise ValueError(f"pixels: expected finite values, got {px.tolist()}")
        self._set_depth(depth)
        if self._fixed is not None:
            u, s, vt = self._fixed
        else:
            np.add(self._desired_xy, error, out=ws.xy)  # s = s* + (s - s*)
            if opts.interaction == "current":
                matrix = ws.fill()
            else:
                matrix = ws.fill(half=True)
                np.add(matrix, self._half_desired, out=matrix)
            try:
                u, s, vt = np.linalg.svd(matrix, full_matrices=False)
            except np.linalg.LinAlgError:  # inf / NaN in L: absurd pixels or depths (overflow)
                raise ValueError(f"interaction matrix not finite for pixels {px.tolist()}, depth {depth!r}") from None
        singular_values = s.tolist()
        rank = self._rank(singular_values)
        gain = opts.adaptive(max(map(abs, error_list))) if opts.adaptive is not None else opts.gain
        error = error.reshape(-1)
        coordinates = np.dot(error, u)  # U^T e, then Sigma^+ U^T e
        if rank < len(singular_values):
            coordinates[rank:] = 0.0
            coordinates[:rank] /= s[:rank]
        else:
            coordinates /= s
        twist = np.dot(coordinates, vt)  # L^+ e
        twist_list = twist.tolist()
        if not math.isfinite(sum(twist_list)):
            raise ValueError(f"twist not finite for pixels {px.tolist()} (singular values {singular_values})")
        factor = gain  # |twist| scale: the gain, lowered to the speed limits
        if opts.max_linear is not None:
            linear = max(abs(twist_list[0]), abs(twist_list[1]), abs(twist_list[2]))
            if linear * factor > opts.max_linear:
                factor = opts.max_linear / linear
        if opts.max_angular is not None:
            angular = max(abs(twist_list[3]), abs(twist_list[4]), abs(twist_list[5]))
            if angular * factor > opts.max_angular:
                factor = opts.max_angular / angular
        twist *= -factor
        return IbvsStep(twist, error, error_px.reshape(-1), rank, s, gain, factor < gain)
