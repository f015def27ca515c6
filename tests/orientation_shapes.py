"""Test patterns for the orientation tests: Tsai Fig. 11's hexagon, square and octagon, anti-aliased.

Vertices are in pixels about the image centre with y up (the Tsai Fig. 5 convention). Each
pattern is placed so that at rest its minimum-width direction is 0 deg: the square's and the
octagon's edges are axis-aligned, and the nonregular hexagon is tall (120 px wide, 200 px high,
two vertical edges), so that it is narrowest along x and its equivalent ellipse's major axis
is vertical.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

SIZE = 400
SQUARE = [(100.0, 100.0), (-100.0, 100.0), (-100.0, -100.0), (100.0, -100.0)]
OCTAGON = [(100 * math.cos(math.pi / 8 + k * math.pi / 4), 100 * math.sin(math.pi / 8 + k * math.pi / 4))
           for k in range(8)]
HEXAGON = [(0.0, 100.0), (60.0, 50.0), (60.0, -50.0), (0.0, -100.0), (-60.0, -50.0), (-60.0, 50.0)]


def turned(vertices: list[tuple[float, float]], angle_deg: float,
           offset: tuple[float, float] = (0.0, 0.0)) -> list[tuple[float, float]]:
    """Vertices rotated counter-clockwise (y up) by `angle_deg` and shifted by `offset` [px]."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return [(c * x - s * y + offset[0], s * x + c * y + offset[1]) for x, y in vertices]


def render(vertices: list[tuple[float, float]], size: int = SIZE, supersample: int = 8) -> np.ndarray:
    """A filled polygon (255) on black (0), uint8, by drawing `supersample` times larger and area-averaging."""
    big = np.zeros((size * supersample, size * supersample), np.uint8)
    c = (size - 1) / 2
    pts = np.array([[c + x, c - y] for x, y in vertices])  # y up -> image rows
    fixed = np.round(((pts + 0.5) * supersample - 0.5) * 256).astype(np.int32)
    cv2.fillPoly(big, [fixed], 255, cv2.LINE_8, 8)
    return cv2.resize(big, (size, size), interpolation=cv2.INTER_AREA)


def render_exact(vertices: list[tuple[float, float]], size: int, samples: int = 16) -> np.ndarray:
    """Float coverage of a convex polygon, from samples x samples point samples per pixel (no rasteriser)."""
    c = (size - 1) / 2
    pts = np.array([[c + x, c - y] for x, y in vertices])
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    us = (np.arange(size)[:, None] + offsets[None, :]).ravel()
    n = len(pts)
    sign = np.sign(sum(pts[i, 0] * pts[(i + 1) % n, 1] - pts[(i + 1) % n, 0] * pts[i, 1] for i in range(n)))
    out = np.zeros((size, size))
    for row in range(size):
        u, v = np.meshgrid(us, row + offsets)
        inside = np.ones(u.shape, bool)
        for i in range(n):
            (x0, y0), (x1, y1) = pts[i], pts[(i + 1) % n]
            inside &= sign * ((x1 - x0) * (v - y0) - (y1 - y0) * (u - x0)) >= 0
        out[row] = inside.reshape(samples, size, samples).mean(axis=(0, 2))
    return out


def rotate(image: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rotate about the image centre, counter-clockwise as displayed, bilinear (like MATLAB imrotate)."""
    h, w = image.shape[:2]
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), angle_deg, 1.0)
    return cv2.warpAffine(image, matrix, (w, h), flags=cv2.INTER_LINEAR)


def wrap_deg(angle: float, period: float) -> float:
    """`angle` reduced to [-period/2, period/2) [deg]."""
    return (angle + period / 2) % period - period / 2


def render_uv(points_uv: np.ndarray, height: int, width: int, supersample: int = 8) -> np.ndarray:
    """A filled polygon given in image pixels (u, v), uint8 255 on 0, supersampled like `render`."""
    big = np.zeros((height * supersample, width * supersample), np.uint8)
    fixed = np.round(((np.asarray(points_uv, float) + 0.5) * supersample - 0.5) * 256).astype(np.int32)
    cv2.fillPoly(big, [fixed], 255, cv2.LINE_8, 8)
    return cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)
