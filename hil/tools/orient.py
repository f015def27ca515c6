"""`hil orient`: the orientation of the largest object in each image (Tsai et al. 2015, Section III).

Each image is read as colour (a grey image as three equal channels). The object is found by
`control.vision.orientation.largest_object_mask`: the background colour is the median of the
image's outermost pixels, each pixel's colour distance to it is thresholded by Otsu, and the
object is the largest blob that does not touch the image border. So it may be darker, lighter
or only differently coloured than a plain background, and anti-aliased edges keep sub-pixel
information. Angles are in degrees, counter-clockwise with the image y axis up (Tsai Fig. 5).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np

from control.vision.orientation import (
    OrientationEstimate,
    Shape,
    estimate_orientation_minarearect,
    estimate_orientation_moments,
    estimate_orientation_projection,
    largest_object_mask,
)

METHODS = ("projection", "moments", "minarearect")
SHAPES = ("square", "rectangle", "polygon")


def orient_image(image: np.ndarray, method: str, shape: Shape,
                 symmetry_deg: float | None = None) -> OrientationEstimate:
    """Orientation of the largest object of a decoded image; ValueError when there is none."""
    mask = largest_object_mask(image)
    if method == "projection":
        return estimate_orientation_projection(mask, shape, symmetry_deg=symmetry_deg)
    if method == "moments":
        return estimate_orientation_moments(mask, shape, symmetry_deg=symmetry_deg)
    if method == "minarearect":
        return estimate_orientation_minarearect(mask, shape, symmetry_deg=symmetry_deg)
    raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def _read(path: str) -> np.ndarray:
    if not Path(path).is_file():
        raise ValueError("no such file")
    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("cannot read it as an image")
    return image


def _valid_symmetry(symmetry_deg: float) -> bool:
    folds = 180.0 / symmetry_deg if symmetry_deg > 0 else 0.0
    return folds >= 1.0 and abs(folds - round(folds)) < 1e-9


def run_orient(images: list[str], method: str = "projection", shape: Shape = "square", as_json: bool = False,
               symmetry_deg: float | None = None, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    """Print one line per image (`IMAGE: ANGLE deg`, or JSON with keys image, method, angle_deg).

    A failed image gets a line on `err` and the others go on; returns 1 if any failed, else 0
    (2 for a `symmetry_deg` that does not fit the shape).
    """
    if symmetry_deg is not None and (shape != "polygon" or not _valid_symmetry(symmetry_deg)):
        print(f"hil orient: --symmetry-deg {symmetry_deg:g} needs --shape polygon and a value 180/k (k = 1, 2, ...)",
              file=err)
        return 2
    failed = False
    for path in images:
        try:
            estimate = orient_image(_read(path), method, shape, symmetry_deg)
        except ValueError as exc:
            print(f"hil orient: {path}: {exc}", file=err)
            failed = True
            continue
        if as_json:
            print(json.dumps({"image": path, "method": method, "angle_deg": round(estimate.angle_deg, 6)}), file=out)
        else:
            print(f"{path}: {estimate.angle_deg:.3f} deg", file=out)
    return 1 if failed else 0
