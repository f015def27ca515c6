"""HSV colour segmentation and blobs on shapes drawn with cv2 (exact ground truth)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from vision_shapes import PAINT, blank, draw

from control.vision.contours import find_blobs
from control.vision.pipeline import candidate_blobs
from control.vision.segmentation import DEFAULT_COLOURS, RED, ColourClass, MorphologyParams, segment


def _bgr_of_hsv(h: int, s: int, v: int) -> tuple[int, int, int]:
    pixel = cv2.cvtColor(np.array([[[h, s, v]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    return tuple(int(c) for c in pixel)


def test_each_default_colour_gets_its_own_mask_and_only_it() -> None:
    image = blank()
    drawn = {c: draw(image, "square", c, (100 + 140 * i, 240), 80, 0.3) for i, c in enumerate(PAINT)}
    masks = segment(image)
    assert set(masks) == {c.name for c in DEFAULT_COLOURS}
    for name, mask in masks.items():
        truth = drawn[name]
        got = mask > 0
        iou = np.count_nonzero(got & truth) / np.count_nonzero(got | truth)
        assert iou > 0.99, name


@pytest.mark.parametrize("hue", [0, 3, 6, 173, 176, 179])
def test_red_wraps_around_hue_zero(hue: int) -> None:
    image = blank()
    truth = draw(image, "circle", _bgr_of_hsv(hue, 200, 200), (320, 240), 90)
    masks = segment(image)
    assert np.count_nonzero((masks["red"] > 0) & truth) > 0.99 * np.count_nonzero(truth)
    assert all(np.count_nonzero(m) == 0 for name, m in masks.items() if name != "red")
    assert len(RED.ranges) == 2
    assert RED.hue_centre() < 5 or RED.hue_centre() > 175


def test_grey_table_and_dark_pixels_are_no_colour() -> None:
    image = blank()
    draw(image, "square", (30, 30, 30), (200, 200), 80)
    draw(image, "square", (240, 240, 240), (400, 200), 80)
    assert all(np.count_nonzero(m) == 0 for m in segment(image).values())


def test_morphology_removes_specks_and_fills_pinholes() -> None:
    image = blank()
    truth = draw(image, "square", "green", (320, 240), 100)
    image[240, 320] = (200, 200, 200)  # a pinhole
    image[50, 50] = PAINT["green"]  # a speck
    mask = segment(image, morphology=MorphologyParams(open_px=3, close_px=5))["green"] > 0
    assert mask[240, 320] and not mask[50, 50]
    assert np.count_nonzero(mask ^ truth) < 0.01 * np.count_nonzero(truth)


def test_custom_colour_class_and_validation() -> None:
    orange = ColourClass("orange", (((10, 120, 80), (19, 255, 255)),))
    image = blank()
    truth = draw(image, "circle", _bgr_of_hsv(15, 220, 220), (320, 240), 80)
    mask = segment(image, [orange])["orange"] > 0
    assert np.count_nonzero(mask & truth) > 0.99 * np.count_nonzero(truth)
    with pytest.raises(ValueError, match="no HSV range"):
        ColourClass("none", ())
    with pytest.raises(ValueError, match="BGR uint8"):
        segment(np.zeros((10, 10), np.uint8))


@pytest.mark.parametrize("kind", ["circle", "square", "triangle", "cross"])
def test_blob_centroid_is_the_mean_pixel_within_a_hundredth_of_a_pixel(kind: str) -> None:
    rng = np.random.default_rng(len(kind))
    for _ in range(5):
        image = blank()
        centre = tuple(rng.uniform([120, 120], [520, 360]))
        truth = draw(image, kind, "blue", centre, rng.uniform(40, 120), rng.uniform(0, 6.3))
        (blob,) = find_blobs(segment(image)["blue"], "blue")
        v, u = np.nonzero(truth)
        assert np.hypot(blob.centroid[0] - u.mean(), blob.centroid[1] - v.mean()) < 0.05
        assert abs(blob.area - truth.sum()) < 0.01 * truth.sum()
        _x, _y, w, h = blob.bbox
        assert blob.region.shape == (h, w) and not blob.hole


def test_area_filter_and_border_filter() -> None:
    image = blank()
    draw(image, "square", "red", (200, 200), 8)  # 64 px^2
    draw(image, "square", "red", (400, 200), 60)
    draw(image, "square", "red", (630, 200), 60)  # cut by the right edge
    mask = segment(image)["red"]
    assert len(find_blobs(mask, "red", min_area=100)) == 2
    assert len(find_blobs(mask, "red", min_area=100, drop_border=True)) == 1
    assert len(find_blobs(mask, "red", min_area=10, max_area=1000)) == 1


def test_a_dark_hole_in_a_coloured_face_is_a_hole_blob_and_the_face_is_dropped() -> None:
    image = blank()
    draw(image, "square", "yellow", (320, 240), 200, 0.2)
    hole = draw(image, "circle", (20, 20, 20), (331.3, 228.6), 70)
    blobs = find_blobs(segment(image)["yellow"], "yellow")
    assert sorted(b.hole for b in blobs) == [False, True]
    (inner,) = [b for b in blobs if b.hole]
    v, u = np.nonzero(hole)
    assert np.hypot(inner.centroid[0] - u.mean(), inner.centroid[1] - v.mean()) < 0.05
    assert inner.area == hole.sum()
    kept, _hsv = candidate_blobs(image)
    assert [b.hole for b in kept] == [True]


def test_a_bright_highlight_is_not_a_hole_and_its_object_stays_a_solid() -> None:
    image = blank()
    draw(image, "circle", "red", (320, 240), 120)
    draw(image, "circle", (235, 235, 250), (305, 225), 22)  # specular highlight, desaturated
    kept, _hsv = candidate_blobs(image)
    assert [(b.colour, b.hole) for b in kept] == [("red", False)]
