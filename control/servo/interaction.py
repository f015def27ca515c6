"""Point features: normalised image coordinates and the interaction matrix (Pan et al. 2018, eq. 3).

Camera frame (OpenCV): x right, y down, z along the optical axis. A point (X, Y, Z) in that frame
has the normalised coordinates x = X/Z, y = Y/Z; when the camera moves with the twist
(vx, vy, vz, wx, wy, wz) [m/s, rad/s], expressed in its own frame, the point's image motion is
(xdot, ydot) = L v with

    L(x, y, Z) = [[-1/Z,    0, x/Z,  x y,  -(1 + x^2),  y],
                  [   0, -1/Z, y/Z,  1 + y^2,   -x y,  -x]]

Speed: every entry of L is a product of one of (1, x, y) with one of (1, x, y, 1/Z), times 0 or
+-1. So the whole matrix of N points is one outer product (N, 3, 4) and one matrix product with a
constant (12, 12) table, whatever N: two array operations instead of a dozen column writes. The
table's coefficients are exact (0, +-1, or +-0.5 for the mean of two matrices), so each entry
is the formula's value with no extra rounding (only the sign of a zero may differ).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["InteractionWorkspace", "normalised", "point_interaction"]


def _coefficients() -> np.ndarray:
    """C (12, 12): L of one point, flattened (x-row then y-row), = products (1, x, y) x (1, x, y, 1/Z) @ C."""
    # product index k = 4 i + j of b_i a_j with b = (1, x, y), a = (1, x, y, 1/Z)
    one, x, y, iz, xx, xy, x_iz, yy, y_iz = 0, 1, 2, 3, 5, 6, 7, 10, 11
    c = np.zeros((12, 12))
    c[iz, 0] = -1.0  # -1/Z
    c[x_iz, 2] = 1.0  # x/Z
    c[xy, 3] = 1.0  # x y
    c[one, 4], c[xx, 4] = -1.0, -1.0  # -(1 + x^2)
    c[y, 5] = 1.0  # y
    c[iz, 7] = -1.0  # -1/Z
    c[y_iz, 8] = 1.0  # y/Z
    c[one, 9], c[yy, 9] = 1.0, 1.0  # 1 + y^2
    c[xy, 10] = -1.0  # -x y
    c[x, 11] = -1.0  # -x
    c.setflags(write=False)
    return c


_COEFFICIENTS = _coefficients()
_HALF_COEFFICIENTS = 0.5 * _COEFFICIENTS
_HALF_COEFFICIENTS.setflags(write=False)


def _points(name: str, value: ArrayLike) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise ValueError(f"{name}: expected an (N, 2) array with N >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {arr.tolist()}")
    return arr


def _depths(value: ArrayLike, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape not in ((), (n,)):
        raise ValueError(f"depth: expected a scalar or shape ({n},) [m], got shape {arr.shape}")
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0.0)):
        raise ValueError(f"depth: expected finite depths > 0 [m], got {arr.tolist()}")
    return np.broadcast_to(arr, (n,))


def normalised(pixels: ArrayLike, camera_matrix: ArrayLike, out: np.ndarray | None = None) -> np.ndarray:
    """Normalised coordinates (N, 2) of pixels (N, 2): x = (u - cx)/fx, y = (v - cy)/fy.

    `camera_matrix` is the 3x3 intrinsic matrix K [px] (skew ignored); no distortion is removed
    (undistort the pixels first when the lens needs it). Writes into `out` when given.
    """
    k = np.asarray(camera_matrix, dtype=float)
    if k.shape != (3, 3):
        raise ValueError(f"camera_matrix: expected a 3x3 matrix, got shape {k.shape}")
    px = np.asarray(pixels, dtype=float)
    if px.ndim != 2 or px.shape[1] != 2:
        raise ValueError(f"pixels: expected an (N, 2) array, got shape {px.shape}")
    out = np.subtract(px, (k[0, 2], k[1, 2]), out=out)
    return np.divide(out, (k[0, 0], k[1, 1]), out=out)


class InteractionWorkspace:
    """Preallocated buffers that build L for N points without allocating: the servo's hot path.

    Write the normalised coordinates into `xy` (N, 2) and the inverse depths [1/m] into
    `inverse_depth` (N,) (both views of one buffer), then `fill()` writes L into `matrix`
    ((2N, 6), `out` when given, C-contiguous). No checks on the values: the caller validates
    once (point_interaction is the checked entry point).
    """

    def __init__(self, n: int, out: np.ndarray | None = None) -> None:
        if n < 1:
            raise ValueError(f"n: expected at least 1 point, got {n}")
        if out is None:
            out = np.empty((2 * n, 6))
        elif out.shape != (2 * n, 6) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out: expected a C-contiguous float64 array of shape {(2 * n, 6)}, "
                             f"got {out.dtype} {out.shape}")
        self.n = n
        factors = np.empty((n, 4))  # a = (1, x, y, 1/Z); b = (1, x, y) is its first three columns
        factors[:, 0] = 1.0
        self.xy: np.ndarray = factors[:, 1:3]
        self.inverse_depth: np.ndarray = factors[:, 3]
        self._b, self._a = factors[:, :3, None], factors[:, None, :]
        self._products = np.empty((n, 3, 4))
        self._flat_products = self._products.reshape(n, 12)
        self.matrix: np.ndarray = out
        self._flat_matrix = out.reshape(n, 12)

    def fill(self, half: bool = False) -> np.ndarray:
        """L (2N, 6) of the points in xy / inverse_depth, written into `matrix`; 0.5 L when `half`."""
        np.multiply(self._b, self._a, out=self._products)
        np.matmul(self._flat_products, _HALF_COEFFICIENTS if half else _COEFFICIENTS, out=self._flat_matrix)
        return self.matrix


def point_interaction(xy: ArrayLike, depth: ArrayLike, out: np.ndarray | None = None) -> np.ndarray:
    """Interaction matrix (2N, 6) of N points (eq. 3): rows 2i, 2i+1 are point i's x- and y-rows.

    `xy` (N, 2) normalised coordinates, `depth` (N,) or scalar Z [m] > 0 in the camera frame.
    Columns (vx, vy, vz, wx, wy, wz) of the camera twist in the camera frame, so that
    d(xy)/dt, flattened, = L @ twist. Writes into `out` ((2N, 6) float64, C-contiguous) when
    given; in a loop, keep an InteractionWorkspace instead (no scratch allocated per call).
    """
    points = _points("xy", xy)
    n = points.shape[0]
    workspace = InteractionWorkspace(n, out)
    workspace.xy[:] = points
    np.divide(1.0, _depths(depth, n), out=workspace.inverse_depth)
    return workspace.fill()
