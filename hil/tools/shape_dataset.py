"""Labelled shape samples from rendered work cells, for training and testing the shape classifier.

Seeded random cells (`random_workcell`, and Pan's `pan_workcell`) are rendered from the
overhead camera and from gripper-camera poses (optical axis straight down, Assumption A1,
random height, position and yaw) under random lighting, blur and noise. Each candidate the
detector would classify (a colour blob or hole for Tsai's labels; an Otsu contour, plain or
split by colour, for Pan's) takes the label of the work-cell item that covers most of its
pixels in `render_labels`, if it also holds most of that item's view (an object half hidden
behind a box, or cut by the image edge, is a fragment); candidates that are mostly something
else (clutter, a cable, the floor) and fragments are counted and skipped. The same seed gives the same samples.

It lives in hil/ because it joins the sim_backends renderer to the control/vision detector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from control.vision.classifier import LABEL_SETS
from control.vision.contours import fill_contour
from control.vision.features import FEATURE_NAMES, shape_features
from control.vision.pipeline import DetectorParams, candidate_blobs, feature_matrix
from control.vision.segmentation import to_hsv
from control.vision.sfra import PAN_EXPECTED_COLOURS, SfraParams, colour_candidate_contours, otsu_contours
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import WorkCell, WorkCellError, pan_workcell, random_workcell
from sim_backends.workcell.render import RenderParams, overhead_camera_pose, render, render_labels

#: Pan's rectangle target is the "square" of the Pan label set
PAN_SHAPE_LABELS = {"triangle": "triangle", "circle": "circle", "cross": "cross", "rectangle": "square"}
#: a candidate is labelled only when one item covers at least this fraction of its pixels ...
MIN_PURITY = 0.85
#: ... and it holds at least this fraction of that item's visible pixels (no fragments)
MIN_COVERAGE = 0.8


@dataclass(frozen=True)
class ShapeDataset:
    """Feature rows (n, len(FEATURE_NAMES)), their labels, and how they were made."""

    features: np.ndarray
    labels: list[str]
    label_set: str
    seed: int
    scenes: int
    views: int
    unmatched: int

    def counts(self) -> dict[str, int]:
        """Samples per label, in the label set's order."""
        return {lab: self.labels.count(lab) for lab in LABEL_SETS[self.label_set]}


def _yawed(pose: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    out = pose.copy()
    out[:3, :3] = pose[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return out


def random_view(rng: np.random.Generator, kind: str) -> np.ndarray:
    """A camera pose (4x4): "overhead" (about 1 m above the table centre), "gripper" (0.42-0.7 m
    over a workspace point, above the boxes' tops) or "pan" (0.2-0.45 m over Pan's targets)."""
    if kind == "overhead":
        pose = overhead_camera_pose(float(rng.uniform(0.95, 1.05)),
                                    (0.25 + float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.02, 0.02))))
        return _yawed(pose, float(rng.uniform(-0.05, 0.05)))
    if kind == "gripper":
        r, a = rng.uniform(0.15, 0.38), rng.uniform(-1.3, 1.3)
        pose = overhead_camera_pose(float(rng.uniform(0.42, 0.7)), (float(r * math.cos(a)), float(r * math.sin(a))))
    elif kind == "pan":
        r, a = rng.uniform(0.2, 0.38), rng.uniform(-1.2, 1.2)
        pose = overhead_camera_pose(float(rng.uniform(0.2, 0.45)), (float(r * math.cos(a)), float(r * math.sin(a))))
    else:
        raise ValueError(f"unknown view kind {kind!r}; choose overhead, gripper or pan")
    return _yawed(pose, float(rng.uniform(-math.pi, math.pi)))


def random_render_params(rng: np.random.Generator) -> RenderParams:
    """Seeded random lighting (gain, offset), blur and sensor noise."""
    return RenderParams.randomised(int(rng.integers(1 << 31)), max_noise=4.0, blurs=(0, 0, 3))


def item_labels(cell: WorkCell, label_set: str) -> dict[str, str]:
    """Work-cell item name -> label of the label set, for the items that have one."""
    if label_set == "tsai":
        out = {o.name: o.kind for o in cell.objects}
        for b in cell.boxes:
            out[f"{b.name}_round"] = "round_hole"
            out[f"{b.name}_square"] = "square_hole"
        return out
    if label_set == "pan":
        return {t.name: PAN_SHAPE_LABELS[t.shape] for t in cell.targets}
    raise ValueError(f"unknown label set {label_set!r}; choose from {', '.join(LABEL_SETS)}")


def random_cell(seed: int, label_set: str) -> WorkCell:
    """A seeded random cell for the label set (Pan's: targets, and from time to time a cable and clutter)."""
    rng = np.random.default_rng(seed)
    for attempt in range(20):
        try:
            if label_set == "tsai":
                return random_workcell(seed + 7919 * attempt, clutter=int(rng.integers(0, 3)))
            if int(rng.integers(4)) == 0:
                return pan_workcell(interference=bool(rng.integers(2)))
            return random_workcell(seed + 7919 * attempt, kinds=(), boxes=False, targets=True,
                                   cables=int(rng.integers(0, 2)), clutter=int(rng.integers(0, 3)))
        except WorkCellError:
            continue
    raise WorkCellError(f"random_cell(seed={seed}, {label_set!r}): no layout fits")


def _majority(labels: np.ndarray, names: list[str], region: np.ndarray, bbox: tuple[int, int, int, int],
              visible: np.ndarray) -> str | None:
    x, y, w, h = bbox
    ids = labels[y:y + h, x:x + w][region]
    if ids.size == 0:
        return None
    counts = np.bincount(ids)
    best = int(counts.argmax())
    if counts[best] < MIN_PURITY * ids.size or counts[best] < MIN_COVERAGE * visible[best]:
        return None
    return names[best]


def view_samples(cell: WorkCell, pose: np.ndarray, label_set: str, params: RenderParams,
                 rng: np.random.Generator, camera: PinholeCamera | None = None,
                 detector: DetectorParams | None = None,
                 sfra: SfraParams | None = None) -> tuple[np.ndarray, list[str], int]:
    """Features, labels and the unmatched-candidate count of one rendered view."""
    camera = camera or PinholeCamera()
    detector = detector or DetectorParams()
    sfra = sfra or SfraParams()
    image = render(cell, pose, camera, params=params, rng=rng)
    labels, names = render_labels(cell, pose, camera)
    wanted = item_labels(cell, label_set)
    visible = np.bincount(labels.ravel(), minlength=len(names))
    if label_set == "tsai" and cell.boxes:  # an object's whole view is what it shows with no box in front
        free, free_names = render_labels(replace(cell, boxes=()), pose, camera)
        free_counts = np.bincount(free.ravel(), minlength=len(free_names))
        for i, name in enumerate(names):
            if name in free_names and name in wanted:
                visible[i] = max(visible[i], free_counts[free_names.index(name)])
    rows: list[np.ndarray] = []
    out: list[str] = []
    unmatched = 0
    if label_set == "tsai":
        blobs, hsv = candidate_blobs(image, detector)
        feats = feature_matrix(blobs, hsv)
        for blob, row in zip(blobs, feats, strict=True):
            name = _majority(labels, names, blob.region, blob.bbox, visible)
            if name in wanted:
                rows.append(row)
                out.append(wanted[name])
            else:
                unmatched += 1
    else:
        hsv = to_hsv(image)
        contours = otsu_contours(image, sfra) + colour_candidate_contours(image, PAN_EXPECTED_COLOURS.values(), sfra)
        for contour in contours:
            bbox = tuple(int(v) for v in cv2.boundingRect(contour))
            name = _majority(labels, names, fill_contour(contour, bbox), bbox, visible)  # type: ignore[arg-type]
            if name in wanted:
                rows.append(shape_features(contour, hsv))
                out.append(wanted[name])
            else:
                unmatched += 1
    feats = np.array(rows) if rows else np.zeros((0, len(FEATURE_NAMES)))
    return feats, out, unmatched


def generate(seed: int, scenes: int, label_set: str, views_per_scene: int = 3) -> ShapeDataset:
    """Samples of `scenes` random cells, each seen from `views_per_scene` random views.

    Tsai's views: the overhead camera first, then gripper views; Pan's: gripper views over the targets.
    """
    if label_set not in LABEL_SETS:
        raise ValueError(f"unknown label set {label_set!r}; choose from {', '.join(LABEL_SETS)}")
    if scenes < 1 or views_per_scene < 1:
        raise ValueError("scenes and views_per_scene must be at least 1")
    rng = np.random.default_rng(seed)
    rows: list[np.ndarray] = []
    labels: list[str] = []
    unmatched = 0
    for _ in range(scenes):
        cell = random_cell(int(rng.integers(1 << 31)), label_set)
        for k in range(views_per_scene):
            kind = "pan" if label_set == "pan" else ("overhead" if k == 0 else "gripper")
            feats, labs, skipped = view_samples(cell, random_view(rng, kind), label_set, random_render_params(rng), rng)
            rows.append(feats)
            labels += labs
            unmatched += skipped
    return ShapeDataset(np.concatenate(rows), labels, label_set, seed, scenes, scenes * views_per_scene, unmatched)
