"""The detector's fast paths give exactly what the plain computations they replace give."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from control.vision.classifier import ShapeClassifier
from control.vision.contours import Blob, blobs_from_masks, blobs_from_windows, soft_region
from control.vision.segmentation import (
    DEFAULT_COLOURS,
    ColourClass,
    MorphologyParams,
    colour_mask,
    segment_hsv,
    segment_windows,
    to_hsv,
)
from hil.tools.shape_dataset import generate, random_render_params, random_view
from sim_backends.workcell import random_workcell
from sim_backends.workcell.render import render

#: nine classes of one range each (two look-up groups), overlapping hues and S/V bands
MANY = tuple(ColourClass(f"c{i}", (((i * 20, 40 + 10 * i, 30), (i * 20 + 30, 255, 255 - 5 * i)),)) for i in range(9))


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    rng = np.random.default_rng(21)
    return [render(random_workcell(40 + i), random_view(rng, "overhead" if i % 3 == 0 else "gripper"),
                   params=random_render_params(rng), rng=rng) for i in range(8)]


@pytest.mark.parametrize(("classes", "morphology"), [(DEFAULT_COLOURS, MorphologyParams()), (MANY, MorphologyParams()),
                                                     (DEFAULT_COLOURS, MorphologyParams(open_px=4, close_px=7)),
                                                     (DEFAULT_COLOURS, MorphologyParams(open_px=0, close_px=0))])
def test_masks_and_blobs_are_the_per_range_full_frame_ones(frames: list[np.ndarray], classes: tuple[ColourClass, ...],
                                                          morphology: MorphologyParams) -> None:
    for frame in frames:
        hsv = to_hsv(frame)
        plain = {c.name: colour_mask(hsv, c, morphology) for c in classes}
        fast = segment_hsv(hsv, classes, morphology)
        assert list(fast) == list(plain)
        assert all(np.array_equal(fast[k], plain[k]) for k in plain)
        old = blobs_from_masks(plain, 80.0, holes=True, drop_border=True)
        new = blobs_from_windows(segment_windows(hsv, classes, morphology), 80.0, holes=True, drop_border=True)
        assert len(new) == len(old)
        for a, b in zip(new, old, strict=True):
            assert (a.colour, a.area, a.centroid, a.bbox, a.hole) == (b.colour, b.area, b.centroid, b.bbox, b.hole)
            assert np.array_equal(a.contour, b.contour) and np.array_equal(a.region, b.region)


def test_predict_is_the_pipelines_predict() -> None:
    data = generate(3, 3, "tsai")
    model = ShapeClassifier("tsai").fit(data.features, data.labels)
    held_out = generate(4, 3, "tsai").features
    assert model.predict(held_out) == [str(v) for v in model.pipeline.predict(held_out)]
    assert [model.predict(row[None])[0] for row in held_out] == model.predict(held_out)


def _plain_soft_region(image_bgr: np.ndarray, blob: Blob, pad: int = 4) -> np.ndarray:
    """soft_region as first written, with numpy means and broadcasting."""
    x, y, w, h = blob.bbox
    height, width = image_bgr.shape[:2]
    x0, y0, x1, y1 = max(x - pad, 0), max(y - pad, 0), min(x + w + pad, width), min(y + h + pad, height)
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    inside[y - y0:y - y0 + h, x - x0:x - x0 + w] = blob.region
    near = cv2.dilate(inside, np.ones((5, 5), np.uint8)) > 0
    core = cv2.erode(inside, np.ones((5, 5), np.uint8)) > 0
    ring = (cv2.dilate(inside, np.ones((2 * pad + 1, 2 * pad + 1), np.uint8)) > 0) & ~near
    if not core.any() or not ring.any():
        return inside.astype(np.float64)
    pixels = image_bgr[y0:y1, x0:x1].astype(np.float64)
    fg, bg = pixels[core].mean(axis=0), pixels[ring].mean(axis=0)
    direction = fg - bg
    if float(direction @ direction) < 10.0 ** 2:
        return inside.astype(np.float64)
    alpha = np.clip(((pixels - bg) @ direction) / float(direction @ direction), 0.0, 1.0)
    alpha[~near] = 0.0
    return alpha


def test_soft_region_is_the_plain_formula(frames: list[np.ndarray]) -> None:
    checked = 0
    for frame in frames:
        for blob in blobs_from_windows(segment_windows(to_hsv(frame)), 80.0, drop_border=True):
            soft, _offset = soft_region(frame, blob)
            assert np.array_equal(soft, _plain_soft_region(frame, blob))
            checked += 1
    assert checked > 30
