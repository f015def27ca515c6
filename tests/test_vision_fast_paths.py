"""The detector's fast paths give exactly what the plain computations they replace give."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from control.vision.classifier import ShapeClassifier
from control.vision.contours import (
    Blob,
    blobs_from_masks,
    blobs_from_windows,
    fill_contour,
    region_centroid,
    soft_region,
)
from control.vision.features import appearance_features, appearance_ring
from control.vision.orientation import (
    _golden_section,
    _width_on,
    boundary_points,
    estimate_orientation_projection,
    modification_rule,
)
from control.vision.pipeline import _largest_component, top_face
from control.vision.scratch import FrameScratch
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


def _plain_top_face(blob: Blob, hsv: np.ndarray, contrast: float = 0.15) -> Blob | None:
    """top_face as first written: numpy means, every component labelled."""
    x, y, w, h = blob.bbox
    value = hsv[y:y + h, x:x + w, 2]
    inside = value[blob.region]
    if inside.size < 16:
        return None
    threshold, _t = cv2.threshold(inside.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    high, low = inside[inside > threshold], inside[inside <= threshold]
    if high.size == 0 or low.size == 0 or float(high.mean() - low.mean()) < contrast * float(high.mean()):
        return None
    bright = (blob.region & (value > threshold)).astype(np.uint8)
    count, components, stats, _c = cv2.connectedComponentsWithStats(bright, connectivity=8)
    if count < 2:
        return None
    face = components == 1 + int(stats[1:, cv2.CC_STAT_AREA].argmax())
    contours, _h = cv2.findContours(face.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    fx, fy, fw, fh = (int(v) for v in cv2.boundingRect(contours[0]))
    region = face[fy:fy + fh, fx:fx + fw]
    centroid = region_centroid(region, (fx + x, fy + y, fw, fh))
    if centroid is None:
        return None
    return Blob(blob.colour, contours[0] + np.array([x, y], np.int32), float(np.count_nonzero(region)), centroid,
                (fx + x, fy + y, fw, fh), region, blob.hole)


def test_top_face_is_the_labelled_one(frames: list[np.ndarray]) -> None:
    faces = 0
    for frame in frames:
        hsv = to_hsv(frame)
        for blob in blobs_from_windows(segment_windows(hsv), 80.0, drop_border=True):
            fast, plain = top_face(blob, hsv), _plain_top_face(blob, hsv)
            assert (fast is None) == (plain is None)
            if fast is not None and plain is not None:
                faces += 1
                assert (fast.area, fast.centroid, fast.bbox, fast.hole) == (plain.area, plain.centroid, plain.bbox,
                                                                             plain.hole)
                assert np.array_equal(fast.contour, plain.contour) and np.array_equal(fast.region, plain.region)
    assert faces > 5


def test_the_largest_component_is_the_labelled_one() -> None:
    """One component: the mask and its one top-level contour; several (nested ones too): the labelling's."""
    rng = np.random.default_rng(5)
    shapes = set()
    for i in range(3000):
        mask = (rng.random(tuple(rng.integers(3, 40, 2))) < rng.uniform(0.2, 0.95) * (i > 0)).astype(np.uint8)
        if rng.random() < 0.5:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        count, components, stats, _c = cv2.connectedComponentsWithStats(mask, connectivity=8)
        face, contour = _largest_component(mask)
        shapes.add(min(count, 3))
        if count < 2:
            assert face is None
            continue
        plain = components == 1 + int(stats[1:, cv2.CC_STAT_AREA].argmax())
        traced, _h = cv2.findContours(plain.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        assert face is not None and np.array_equal(face, plain) and np.array_equal(contour, traced[0])
    assert shapes == {1, 2, 3}


def _plain_appearance(contour: np.ndarray, hsv: np.ndarray, inner: bool = False) -> np.ndarray:
    """appearance_features as first written, with numpy means (whole-frame HSV)."""
    height, width = hsv.shape[:2]
    x, y, w, h = cv2.boundingRect(contour)
    ring = appearance_ring(w, h)
    x0, y0, x1, y1 = max(x - ring, 0), max(y - ring, 0), min(x + w + ring, width), min(y + h + ring, height)
    inside = fill_contour(contour, (x0, y0, x1 - x0, y1 - y0))
    kernel = np.ones((2 * ring + 1, 2 * ring + 1), np.uint8)
    around = cv2.dilate(inside.astype(np.uint8), kernel).astype(bool) & ~inside
    roi = hsv[y0:y1, x0:x1]
    if not inside.any():
        return np.array([0.0, 0.0, 0.0, float(inner)])
    value_in = float(roi[..., 2][inside].mean()) / 255.0
    sat_in = float(roi[..., 1][inside].mean()) / 255.0
    value_out = float(roi[..., 2][around].mean()) / 255.0 if around.any() else value_in
    return np.array([value_in, sat_in, value_in - value_out, float(inner)])


def test_appearance_features_are_the_numpy_means(frames: list[np.ndarray]) -> None:
    checked = 0
    for frame in frames:
        hsv = to_hsv(frame)
        for blob in blobs_from_windows(segment_windows(hsv), 80.0, drop_border=True):
            fast = appearance_features(blob.contour, hsv, blob.hole)
            assert fast.tobytes() == _plain_appearance(blob.contour, hsv, blob.hole).tobytes()
            checked += 1
    assert checked > 30


def _plain_projection(mask: np.ndarray) -> tuple[float, float | None, int]:
    """estimate_orientation_projection(mask, "square") as first written: np.nonzero, mean, .max() and .min()."""
    points = _plain_boundary_points(mask, 1.0)  # the blur of sigma 1 px, padded by 4
    idx = cv2.convexHull((points - points.mean(axis=0)).astype(np.float32), returnPoints=False)
    hull = points[np.asarray(idx).reshape(-1)]

    def width(theta: float) -> float:
        proj = hull @ np.array([math.cos(theta), math.sin(theta)])
        return float(proj.max() - proj.min())

    step = math.pi / 180
    thetas = -math.pi / 2 + step * np.arange(180)
    proj = hull @ np.vstack([np.cos(thetas), np.sin(thetas)])
    k = int(np.argmin(proj.max(axis=0) - proj.min(axis=0)))
    theta_hat, iterations = _golden_section(width, float(thetas[k]) - step, float(thetas[k]) + step, 1e-6)
    return modification_rule((theta_hat + math.pi / 2) % math.pi - math.pi / 2), width(theta_hat), iterations


def test_projection_orientation_is_the_plain_search(frames: list[np.ndarray]) -> None:
    checked = 0
    for frame in frames:
        for blob in blobs_from_windows(segment_windows(to_hsv(frame)), 80.0, drop_border=True):
            for mask in (soft_region(frame, blob)[0], blob.region):
                try:
                    plain = _plain_projection(mask)
                except ValueError:
                    continue
                fast = estimate_orientation_projection(mask, "square")
                assert (fast.angle_rad, fast.d_min, fast.iterations) == plain
                checked += 1
    assert checked > 30


def _plain_boundary_points(mask: np.ndarray, sigma: float) -> np.ndarray:
    """boundary_points of a float mask as first written: np.nonzero per axis, column_stack, concatenate."""
    pad = 1 + math.ceil(3.0 * sigma)
    img = np.zeros((mask.shape[0] + 2 * pad, mask.shape[1] + 2 * pad))
    img[pad:-pad, pad:-pad] = mask.astype(np.float64)
    if sigma > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    h = img.shape[0] - 2 * pad
    inside = img >= 0.5
    pts = []
    for axis in (1, 0):
        a, b = (img[:, :-1], img[:, 1:]) if axis == 1 else (img[:-1, :], img[1:, :])
        ia, ib = (inside[:, :-1], inside[:, 1:]) if axis == 1 else (inside[:-1, :], inside[1:, :])
        rows, cols = np.nonzero(ia != ib)
        av, bv = a[rows, cols], b[rows, cols]
        t = (0.5 - av) / (bv - av)
        u = cols + t if axis == 1 else cols.astype(np.float64)
        v = rows.astype(np.float64) if axis == 1 else rows + t
        pts.append(np.column_stack([u - pad, (h - 1) - (v - pad)]))
    return np.concatenate(pts)


def test_boundary_points_are_the_stacked_per_axis_crossings(frames: list[np.ndarray]) -> None:
    checked = 0
    for frame in frames:
        for blob in blobs_from_windows(segment_windows(to_hsv(frame)), 80.0, drop_border=True):
            for mask in (soft_region(frame, blob)[0], blob.region.astype(np.float64)):
                for sigma in (0.0, 1.0, 1.7):
                    fast, plain = boundary_points(mask, smooth_sigma=sigma), _plain_boundary_points(mask, sigma)
                    assert fast.shape == plain.shape and fast.dtype == plain.dtype and fast.tobytes() == plain.tobytes()
                    checked += 1
    assert checked > 90
    assert boundary_points(np.zeros((5, 5))).shape == (0, 2)


def test_predict_refuses_a_non_finite_row_as_the_pipeline_does() -> None:
    data = generate(3, 3, "tsai")
    model = ShapeClassifier("tsai").fit(data.features, data.labels)
    bad = data.features[:2].copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.predict(bad)
    with pytest.raises(ValueError, match="NaN"):
        model.pipeline.predict(bad)


def test_one_colour_windows_are_the_many_colour_ones(frames: list[np.ndarray]) -> None:
    """A class segmented alone (the tracker's case: inRange) gives its window of the look-up-table pass."""
    windows = 0
    for frame in frames:
        hsv = to_hsv(frame)
        for origin in ((0, 0), (37, 21)):
            part = hsv[origin[1]:origin[1] + 300, origin[0]:origin[0] + 400]
            shape = hsv.shape[:2]
            together = {w.colour: w for w in segment_windows(part, DEFAULT_COLOURS + MANY[:1], origin=origin,
                                                             image_shape=shape)}
            for c in DEFAULT_COLOURS:
                alone = segment_windows(part, (c,), origin=origin, image_shape=shape)
                if c.name not in together:
                    assert alone == []
                    continue
                (w,) = alone
                windows += 1
                assert (w.colour, w.origin, w.image_shape) == (c.name, together[c.name].origin, shape)
                assert np.array_equal(w.mask, together[c.name].mask) and w.mask.dtype == np.uint8
    assert windows > 20


def test_the_width_is_numpys_max_minus_min_of_the_projections() -> None:
    """`_width_on`'s one minMaxLoc gives numpy's `proj.max() - proj.min()` of the same product, bit for bit."""
    rng = np.random.default_rng(8)
    for _ in range(400):
        n = int(rng.integers(1, 90))
        points = rng.uniform(-1, 1, (n, 2)) * rng.choice([1e-3, 1.0, 60.0, 1e4])
        if rng.random() < 0.2:
            points = np.round(points)  # ties and zeros
        width = _width_on(points)
        for theta in [*rng.uniform(-math.pi, math.pi, 8).tolist(), 0.0, math.pi / 2, -math.pi / 4]:
            proj = points @ np.array([math.cos(theta), math.sin(theta)])
            fast = width(theta)
            assert type(fast) is float and np.float64(fast).tobytes() == (proj.max() - proj.min()).tobytes()


def test_a_window_is_converted_to_hsv_as_the_frame_is(frames: list[np.ndarray]) -> None:
    """A window of a frame (rows not contiguous) converted through a scratch copy gives the frame's own HSV there."""
    rng = np.random.default_rng(13)
    scratch = FrameScratch()
    for frame in frames:
        whole = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        for _ in range(12):
            h, w = (int(v) for v in rng.integers(1, 320, 2))
            y, x = int(rng.integers(0, frame.shape[0] - h + 1)), int(rng.integers(0, frame.shape[1] - w + 1))
            window = frame[y:y + h, x:x + w]
            fast = to_hsv(window, scratch)
            assert fast.shape == (h, w, 3) and np.array_equal(fast, whole[y:y + h, x:x + w])
            assert np.array_equal(fast, to_hsv(window))
        assert np.array_equal(to_hsv(frame, scratch), whole)
