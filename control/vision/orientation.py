"""Orientation of a polygon object from its image (Tsai et al. 2015, Section III, eqs. 1-5).

Convention (Tsai Fig. 5, and the bench's `sim_backends.pinhole.image_angle_of_square`): a
boundary pixel (u, v) becomes p = [u, (h-1) - v], so angles are counter-clockwise positive with
the image y axis up. The orientation reported by every method here is the same direction: the
unit vector n_theta (eq. 1) along which the object is narrowest. For a square that is an edge
direction, reduced to [-45, 45] deg by eq. 5; for a rectangle the direction of its short side
(the normal of its long sides), in (-90, 90] deg; for a general convex polygon the minimum-width
direction modulo the shape's rotational symmetry, in [-s/2, s/2).

Projection method: the boundary-point set (eq. 2's Omega_B) is taken at sub-pixel precision, as
the 0.5 iso-level crossings of the (grey, anti-aliased or binary) mask on the pixel grid, i.e.
the vertices marching squares would produce, after a light Gaussian smoothing of the mask
(sigma 1 px by default); the width d(theta) (eqs. 2-3) only depends on their convex hull. An
initial bracketing samples d on [-90, 90) deg in 1-deg steps and keeps the neighbours of the
lowest sample (Tsai bracket "the first minimum"; for a square both minima are the same
orientation, for a rectangle only the lower one is); golden-section search then minimises d
inside that bracket (eq. 4).

Baselines: image moments (the equivalent ellipse, which fails on regular polygons because their
second moments are isotropic) and `cv2.minAreaRect` on the same sub-pixel boundary points.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

__all__ = [
    "DEFAULT_SMOOTH_SIGMA",
    "OrientationEstimate",
    "Shape",
    "boundary_points",
    "estimate_orientation_minarearect",
    "estimate_orientation_moments",
    "estimate_orientation_projection",
    "largest_object_mask",
    "modification_rule",
    "projection_width",
]

Shape = Literal["square", "rectangle", "polygon"]
"""Which reduction of the minimum-width direction is reported (see the module docstring)."""

_SHAPES = ("square", "rectangle", "polygon")
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # 1/golden ratio
DEFAULT_SMOOTH_SIGMA = 1.0
"""Gaussian smoothing [px] of a mask before its boundary is taken (see `boundary_points`)."""


@dataclass(frozen=True)
class OrientationEstimate:
    """An orientation estimate: `angle_rad` in the Tsai Fig. 5 convention, reduced for the shape.

    `method` names the estimator ("projection", "moments", "minarearect"); `d_min` is the
    object's minimum width [px] where the method measures one (None for moments); `iterations`
    counts golden-section steps (0 for the closed-form baselines).
    """

    angle_rad: float
    method: str
    d_min: float | None
    iterations: int

    @property
    def angle_deg(self) -> float:
        """`angle_rad` in degrees."""
        return math.degrees(self.angle_rad)


def _unit_image(mask: np.ndarray) -> np.ndarray:
    """A 2-D mask as float64 in [0, 1]: bool as is, integers over their range (0/1 kept), floats as is."""
    arr = np.asarray(mask)
    if arr.ndim != 2 or min(arr.shape) < 1:
        raise ValueError(f"mask must be a 2-D image, got shape {arr.shape}")
    if arr.dtype == bool:
        return arr.astype(np.float64)
    if np.issubdtype(arr.dtype, np.integer):
        scale = 1.0 if arr.size == 0 or arr.max() <= 1 else float(np.iinfo(arr.dtype).max)
        return arr.astype(np.float64) / scale
    if np.issubdtype(arr.dtype, np.floating):
        out = arr.astype(np.float64)
        if not np.all(np.isfinite(out)):
            raise ValueError("mask must be finite")
        return out
    raise ValueError(f"mask must be bool, integer or float, got {arr.dtype}")


def boundary_points(mask: np.ndarray, level: float = 0.5, smooth_sigma: float = DEFAULT_SMOOTH_SIGMA) -> np.ndarray:
    """Eq. 2's boundary-point set Omega_B at sub-pixel precision, as (N, 2) points p = [u, (h-1) - v].

    `mask` is a 2-D object mask: bool, uint8 (0..255, or 0/1) or float in [0, 1], binary or
    with anti-aliased (grey) edges. The points are where the mask crosses `level` along the rows
    and columns of the pixel grid, linearly interpolated between neighbouring pixel centres
    (integer (u, v)). The mask is first smoothed by a Gaussian of `smooth_sigma` [px] (0: not
    at all), which makes the edge profile nearly linear where it crosses `level` and so removes
    most of the interpolation error of anti-aliased and binary edges. The mask is padded with
    background so an object cut by the image edge still has a closed boundary. Empty (N = 0)
    when nothing crosses `level`.
    """
    if not smooth_sigma >= 0.0:
        raise ValueError(f"smooth_sigma must be >= 0, got {smooth_sigma}")
    pad = 1 + math.ceil(3.0 * smooth_sigma)
    arr = np.asarray(mask)
    if arr.dtype == np.float64 and arr.ndim == 2 and min(arr.shape) >= 1:  # `_unit_image` would copy it as is
        if not np.isfinite(arr).all():
            raise ValueError("mask must be finite")
        unit = arr
    else:
        unit = _unit_image(arr)
    img = np.zeros((unit.shape[0] + 2 * pad, unit.shape[1] + 2 * pad))
    img[pad:-pad, pad:-pad] = unit
    if smooth_sigma > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), smooth_sigma)
    h = img.shape[0] - 2 * pad
    inside = img >= level
    # the crossings along rows (u varies), then along columns (v varies): np.nonzero(ia != ib) in the same
    # (row-major) order, as flat indices (cheaper to find), each axis's points written into its rows of one
    # (N, 2) array (what stacking the two columns and concatenating the axes gives)
    along_rows = (inside[:, :-1] != inside[:, 1:]).ravel().nonzero()[0]
    along_cols = (inside[:-1, :] != inside[1:, :]).ravel().nonzero()[0]
    pts = np.empty((along_rows.size + along_cols.size, 2))
    for axis, flat, out in ((1, along_rows, pts[:along_rows.size]), (0, along_cols, pts[along_rows.size:])):
        a = img[:, :-1] if axis == 1 else img[:-1, :]
        b = img[:, 1:] if axis == 1 else img[1:, :]
        rows, cols = np.divmod(flat, a.shape[1])
        av, bv = a[rows, cols], b[rows, cols]
        t = (level - av) / (bv - av)
        u = cols + t if axis == 1 else cols.astype(np.float64)
        v = rows.astype(np.float64) if axis == 1 else rows + t
        out[:, 0] = u - pad
        out[:, 1] = (h - 1) - (v - pad)
    return pts


def _as_points(points: np.ndarray) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("points must be finite")
    return arr


def projection_width(points: np.ndarray, theta: float) -> float:
    """Eqs. 2-3: d(theta) = max - min of the projections p^T n_theta of the (N, 2) points [px]."""
    pts = _as_points(points)
    if pts.shape[0] == 0:
        raise ValueError("points must not be empty")
    return _width(pts, theta)


#: the reductions behind ndarray.max and .min, called directly (the bracketing's per-angle widths)
_MAX, _MIN = np.maximum.reduce, np.minimum.reduce
#: the smallest and the largest element of an array in one call (exact: each is one of the elements)
_MIN_MAX = cv2.minMaxLoc


def _width(points: np.ndarray, theta: float) -> float:
    return _width_on(points)(theta)


def _width_on(points: np.ndarray) -> Callable[[float], float]:
    """`_width` on `points` as a function of theta, filling one direction vector in place (the golden
    section evaluates it ~25 times: the same product, less to allocate).

    The largest and the smallest projection are found by one `cv2.minMaxLoc` instead of numpy's two
    reductions: both pick elements of the same (finite) products, so their difference is the same float.
    """
    direction = np.empty(2)

    def width(theta: float) -> float:
        direction[0], direction[1] = math.cos(theta), math.sin(theta)
        low, high, _low_at, _high_at = _MIN_MAX(points @ direction)
        return high - low

    return width


def _widths(hull: np.ndarray, thetas: np.ndarray, directions: np.ndarray | None = None) -> np.ndarray:
    """d at each of `thetas`; `directions`, if given, is their (cos, sin) stack (`_bracket`'s)."""
    proj = hull @ (np.vstack([np.cos(thetas), np.sin(thetas)]) if directions is None else directions)
    return _MAX(proj, axis=0) - _MIN(proj, axis=0)


@functools.lru_cache(maxsize=8)
def _bracket(count: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The bracketing's `count` angles on [-90, 90) deg, their (cos, sin) stack and the step (read-only, made once)."""
    step = math.pi / count
    thetas = -math.pi / 2 + step * np.arange(count)
    directions = np.vstack([np.cos(thetas), np.sin(thetas)])
    thetas.setflags(write=False)
    directions.setflags(write=False)
    return thetas, directions, step


def modification_rule(theta_hat: float) -> float:
    """Eq. 5: a square's orientation theta_c in [-pi/4, pi/4] from the line-search result [rad]."""
    if abs(theta_hat) <= math.pi / 4:
        return theta_hat
    return theta_hat - math.pi / 2 if theta_hat > 0 else theta_hat + math.pi / 2


def _symmetry(shape: str, symmetry_deg: float | None) -> float:
    """The period [rad] by which `shape` reduces its angle (validated)."""
    if shape not in _SHAPES:
        raise ValueError(f"shape must be one of {', '.join(_SHAPES)}, got {shape!r}")
    if shape != "polygon":
        if symmetry_deg is not None:
            raise ValueError(f"symmetry_deg applies to shape 'polygon' only (a {shape}'s is implied)")
        return math.pi / 2 if shape == "square" else math.pi
    if symmetry_deg is None:
        return math.pi
    folds = 180.0 / float(symmetry_deg) if symmetry_deg > 0 else 0.0
    if not (folds >= 1.0 and abs(folds - round(folds)) < 1e-9):
        raise ValueError(f"symmetry_deg must be 180/k deg for an integer k >= 1, got {symmetry_deg}")
    return math.pi / round(folds)


def _reduce(angle: float, shape: str, period: float) -> float:
    """Reduce a direction angle [rad] (defined modulo pi) to the shape's reporting range."""
    if shape == "square":
        return modification_rule((angle + math.pi / 2) % math.pi - math.pi / 2)
    if shape == "rectangle":
        out = (angle + math.pi / 2) % math.pi - math.pi / 2  # [-pi/2, pi/2)
        return math.pi / 2 if out <= -math.pi / 2 else out  # (-pi/2, pi/2]
    return (angle + period / 2) % period - period / 2


def _golden_section(f: Callable[[float], float], lo: float, hi: float, tol: float) -> tuple[float, int]:
    """Minimise a unimodal f on [lo, hi] to an interval shorter than `tol`; (argmin, iterations)."""
    a, b = lo, hi
    c, d = b - _INV_PHI * (b - a), a + _INV_PHI * (b - a)
    fc, fd = f(c), f(d)
    iterations = 0
    while b - a > tol:
        iterations += 1
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _INV_PHI * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _INV_PHI * (b - a)
            fd = f(d)
    return (a + b) / 2, iterations


def _source_points(source: np.ndarray, smooth_sigma: float) -> np.ndarray:
    """Boundary points (Tsai coordinates) from an image or an (N, 2) point array."""
    arr = np.asarray(source)
    if arr.ndim == 2 and arr.shape[1] == 2 and np.issubdtype(arr.dtype, np.floating):
        pts = _as_points(arr)
    else:
        pts = boundary_points(arr, smooth_sigma=smooth_sigma)
    if pts.shape[0] < 3:
        raise ValueError("no object boundary found (fewer than 3 boundary points)")
    return pts


def _hull(points: np.ndarray) -> np.ndarray:
    centre = np.add.reduce(points, axis=0) / points.shape[0]  # points.mean(axis=0), without its wrapper
    idx = cv2.convexHull((points - centre).astype(np.float32), returnPoints=False)
    return points[np.asarray(idx).reshape(-1)]


def estimate_orientation_projection(source: np.ndarray, shape: Shape = "square", *,
                                    symmetry_deg: float | None = None, bracket_step_deg: float = 1.0,
                                    tol_rad: float = 1e-6,
                                    smooth_sigma: float = DEFAULT_SMOOTH_SIGMA) -> OrientationEstimate:
    """Tsai eqs. 1-5: the direction of minimum projection width, by bracketing and golden-section search.

    `source` is a 2-D mask (see `boundary_points`) or a float (N, 2) array of boundary points
    already in Tsai coordinates p = [u, (h-1) - v] (a mask must be at least 3 pixels wide and a
    point array float, so the two never collide). `shape` "square" applies eq. 5 (result in
    [-45, 45] deg), "rectangle" reports eq. 4's result in (-90, 90] deg, "polygon" reduces it
    modulo `symmetry_deg` (default 180; 45 for a regular octagon) to [-s/2, s/2).
    `smooth_sigma` is passed to `boundary_points`. Raises ValueError when the mask holds no object.
    """
    period = _symmetry(shape, symmetry_deg)
    if not 0.0 < bracket_step_deg <= 45.0:
        raise ValueError(f"bracket_step_deg must be in (0, 45], got {bracket_step_deg}")
    if not tol_rad > 0.0:
        raise ValueError(f"tol_rad must be positive, got {tol_rad}")
    hull = _hull(_source_points(source, smooth_sigma))
    # Initial bracketing: sample d on [-90, 90) deg; the lowest sample (the first one on ties)
    # and its neighbours bracket the minimum, on which d is unimodal.
    thetas, directions, step = _bracket(max(4, math.ceil(180.0 / bracket_step_deg)))
    k = int(np.argmin(_widths(hull, thetas, directions)))
    width = _width_on(hull)
    theta_hat, iterations = _golden_section(width, float(thetas[k]) - step, float(thetas[k]) + step, tol_rad)
    d_min = width(theta_hat)
    return OrientationEstimate(_reduce(theta_hat, shape, period), "projection", d_min, iterations)


def estimate_orientation_moments(mask: np.ndarray, shape: Shape = "square", *,
                                 symmetry_deg: float | None = None) -> OrientationEstimate:
    """Image-moments baseline: the equivalent ellipse's axis, 0.5 atan2(2 mu11, mu20 - mu02), y up.

    Grey-level moments of the mask (anti-aliased edges weigh by coverage). The formula gives the
    major axis; the minor axis (+90 deg) is reported, so that the angle names the same direction
    as the projection method (the narrow direction of an elongated shape; for a square the 90 deg
    is absorbed by eq. 5). Meaningless on regular polygons, whose second moments are isotropic.
    """
    period = _symmetry(shape, symmetry_deg)
    img = _unit_image(mask)
    m = cv2.moments(img.astype(np.float32))
    if m["m00"] <= 0.0:
        raise ValueError("no object in mask (zero area)")
    mu11_up = -m["mu11"]  # v -> (h-1) - v flips the sign of the mixed moment
    major = 0.5 * math.atan2(2.0 * mu11_up, m["mu20"] - m["mu02"])
    return OrientationEstimate(_reduce(major + math.pi / 2, shape, period), "moments", None, 0)


def estimate_orientation_minarearect(source: np.ndarray, shape: Shape = "square", *,
                                     symmetry_deg: float | None = None,
                                     smooth_sigma: float = DEFAULT_SMOOTH_SIGMA) -> OrientationEstimate:
    """`cv2.minAreaRect` baseline on the same sub-pixel boundary points: the rectangle's short-side direction.

    The edge is chosen from the box corners, not from OpenCV's angle field (whose range changed
    between versions): the direction of the shorter side, i.e. across the rectangle's narrow
    width, matching the projection method. `source` as for `estimate_orientation_projection`.
    """
    period = _symmetry(shape, symmetry_deg)
    pts = _source_points(source, smooth_sigma)
    centre = pts.mean(axis=0)
    box = cv2.boxPoints(cv2.minAreaRect((pts - centre).astype(np.float32))).astype(np.float64)
    e1, e2 = box[1] - box[0], box[2] - box[1]
    short = e1 if np.hypot(*e1) <= np.hypot(*e2) else e2
    angle = math.atan2(float(short[1]), float(short[0]))
    return OrientationEstimate(_reduce(angle, shape, period), "minarearect", float(np.hypot(*short)), 0)


def _otsu(values: np.ndarray, bins: int = 256) -> float:
    """Otsu's threshold of a 1-D float sample (between-class variance maximised over a histogram)."""
    hist, edges = np.histogram(values, bins=bins)
    centres = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(hist).astype(np.float64)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * centres)
    m0 = s0 / np.maximum(w0, 1)
    m1 = (s0[-1] - s0) / np.maximum(w1, 1)
    between = w0 * w1 * (m0 - m1) ** 2
    return float(edges[int(np.argmax(between[:-1])) + 1])


def largest_object_mask(image: np.ndarray, min_contrast: float = 0.04, min_area: int = 16) -> np.ndarray:
    """A soft (float, [0, 1]) mask of the largest object of an image on a plain background.

    `image` is grey (H, W) or colour (H, W, C), uint8 or float in [0, 1]. The background colour
    is the median of the image's outermost pixels; each pixel's distance to it in colour space
    is thresholded by Otsu, so the object may be darker, lighter or just of another colour.
    The object is the largest 8-connected component that does not touch the image border. Its
    mask is the distance divided by the object's own (median interior) distance, clipped to
    [0, 1]: an anti-aliased edge pixel that mixes object and background keeps its coverage,
    which `boundary_points` turns into a sub-pixel boundary. Raises ValueError when there is
    no such object (uniform image, contrast under `min_contrast`, or only border-touching blobs).
    """
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[0] < 3 or arr.shape[1] < 3:
        raise ValueError(f"image must be (H, W) or (H, W, C) with H, W >= 3, got {np.shape(image)}")
    img = arr.astype(np.float64) / (255.0 if arr.dtype == np.uint8 else 1.0)
    frame = np.concatenate([img[0], img[-1], img[1:-1, 0], img[1:-1, -1]])
    background = np.median(frame, axis=0)
    dist = np.sqrt(((img - background) ** 2).sum(axis=2))
    if dist.max() < min_contrast:
        raise ValueError("no object found (the image is uniform)")
    binary = (dist > max(_otsu(dist.ravel()), min_contrast / 2)).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    h, w = binary.shape
    best, best_area = 0, 0
    for i in range(1, n):
        x, y, bw, bh, area = (int(s) for s in stats[i])
        if x == 0 or y == 0 or x + bw == w or y + bh == h:
            continue
        if area >= min_area and area > best_area:
            best, best_area = i, area
    if best == 0:
        raise ValueError("no object found (no blob clear of the image border)")
    component = (labels == best).astype(np.uint8)
    interior = cv2.erode(component, np.ones((5, 5), np.uint8)) > 0
    level = float(np.median(dist[interior] if interior.any() else dist[component > 0]))
    if level < min_contrast:
        raise ValueError("no object found (contrast too low)")
    near = cv2.dilate(component, np.ones((7, 7), np.uint8)) > 0
    return np.where(near, np.clip(dist / level, 0.0, 1.0), 0.0)
