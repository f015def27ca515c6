"""Shapes drawn with cv2 for the vision tests: exact masks, known centroids, no renderer needed."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim_backends.workcell.layout import COLOURS, PALETTE

#: BGR of each colour's paint, and of the table: the work cell's (one colour table)
PAINT = {c: PALETTE[c] for c in COLOURS}
TABLE = PALETTE["table"]
SIZE = (480, 640)


def polygon(kind: str, centre: tuple[float, float], size: float, angle: float) -> np.ndarray:
    """Vertices (N, 2) float of a square, triangle or cross of circumradius-ish `size` [px]."""
    if kind == "square":
        base = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * size / 2
    elif kind == "triangle":
        a = np.radians([90, 210, 330])
        base = np.stack([np.cos(a), -np.sin(a)], axis=1) * size * 0.6
    elif kind == "cross":
        t = 1 / 6
        q = [(-t, -0.5), (t, -0.5), (t, -t), (0.5, -t), (0.5, t), (t, t), (t, 0.5), (-t, 0.5), (-t, t), (-0.5, t),
             (-0.5, -t), (-t, -t)]
        base = np.array(q, float) * size
    else:
        raise ValueError(kind)
    c, s = math.cos(angle), math.sin(angle)
    return base @ np.array([[c, s], [-s, c]]) + np.asarray(centre)


@dataclass
class Drawn:
    kind: str
    colour: str
    mask: np.ndarray  # bool, the shape's own pixels

    @property
    def centroid(self) -> tuple[float, float]:
        v, u = np.nonzero(self.mask)
        return float(u.mean()), float(v.mean())


def draw(image: np.ndarray, kind: str, colour: str | tuple[int, int, int], centre: tuple[float, float], size: float,
         angle: float = 0.0) -> np.ndarray:
    """Draw a filled circle/square/triangle/cross (anti-aliasing off); returns its bool mask."""
    mask = np.zeros(image.shape[:2], np.uint8)
    shift = 4
    if kind == "circle":
        cv2.circle(mask, (round(centre[0] * 16), round(centre[1] * 16)), round(size / 2 * 16), 255, -1,
                   cv2.LINE_8, shift)
    else:
        pts = np.round(polygon(kind, centre, size, angle) * 16).astype(np.int32)
        cv2.fillPoly(mask, [pts], 255, cv2.LINE_8, shift)
    bgr = PAINT[colour] if isinstance(colour, str) else colour
    image[mask > 0] = bgr
    return mask > 0


def blank() -> np.ndarray:
    """A plain table-coloured 640x480 BGR image."""
    image = np.empty((*SIZE, 3), np.uint8)
    image[:] = TABLE
    return image


def add_noise(image: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    noisy = image.astype(float) + rng.normal(scale=sigma, size=image.shape)
    return np.clip(noisy, 0, 255).astype(np.uint8)


PAN_COLOURS = {"triangle": "red", "circle": "green", "cross": "blue", "square": "yellow"}


def pan_scene(rng: np.random.Generator, interference: bool = False) -> tuple[np.ndarray, list[Drawn]]:
    """Pan's four feature points (one per shape, its own colour) on a table, optionally with
    interference: look-alike shapes of a wrong colour or dark grey, a cable and a bench edge."""
    image = blank()
    image[:] = np.clip(np.array(TABLE) + rng.integers(-25, 15), 0, 255)
    cells = [(u, v) for u in (90, 230, 370, 510) for v in (100, 240, 370)]
    order = rng.permutation(len(cells))
    truths: list[Drawn] = []
    for i, kind in enumerate(PAN_COLOURS):
        u, v = cells[order[i]]
        centre = (u + rng.uniform(-8, 8), v + rng.uniform(-8, 8))
        mask = draw(image, kind, PAN_COLOURS[kind], centre, rng.uniform(45, 70), rng.uniform(0, 2 * np.pi))
        truths.append(Drawn(kind, PAN_COLOURS[kind], mask))
    if interference:
        kinds = list(PAN_COLOURS)
        for j in range(4, 4 + int(rng.integers(3, 6))):
            u, v = cells[order[j]]
            kind = kinds[int(rng.integers(4))]
            wrong = [c for c in PAINT if c != PAN_COLOURS[kind]]
            grey = tuple(int(g) for g in int(rng.integers(30, 110)) + rng.integers(-6, 7, 3))
            paint: str | tuple[int, int, int] = wrong[int(rng.integers(len(wrong)))] if rng.random() < 0.6 else grey
            draw(image, kind, paint, (u + rng.uniform(-8, 8), v + rng.uniform(-8, 8)), rng.uniform(45, 70),
                 rng.uniform(0, 2 * np.pi))
        t = np.linspace(0, 1, 40)
        if rng.random() < 0.5:  # a cable along a gap between the columns or the rows of cells
            u = rng.choice([160, 300, 440]) + 4 * np.sin(2 * np.pi * (t * 3 + rng.random()))
            pts = np.stack([u, 20 + 400 * t], axis=1)
        else:
            v = rng.choice([170, 305]) + 4 * np.sin(2 * np.pi * (t * 3 + rng.random()))
            pts = np.stack([30 + 580 * t, v], axis=1)
        cv2.polylines(image, [pts.astype(np.int32)], False, (25, 25, 25), int(rng.integers(4, 8)))
        image[-int(rng.integers(18, 36)):, :] = (50, 50, 50)  # the workbench's edge
    image = cv2.GaussianBlur(image, (3, 3), 0)
    return add_noise(image, rng, rng.uniform(1.0, 4.0)), truths
