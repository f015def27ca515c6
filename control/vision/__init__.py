"""control.vision: pure image algorithms (arrays in, arrays out)."""

from control.vision.classifier import LABEL_SETS, ModelError, ShapeClassifier
from control.vision.contours import Blob, blobs_from_masks, find_blobs
from control.vision.features import FEATURE_NAMES, FEATURE_VERSION, shape_features
from control.vision.orientation import (
    OrientationEstimate,
    boundary_points,
    estimate_orientation_minarearect,
    estimate_orientation_moments,
    estimate_orientation_projection,
    largest_object_mask,
    modification_rule,
    projection_width,
)
from control.vision.pipeline import Detection, DetectorParams, ShapeDetector, detect
from control.vision.segmentation import ColourClass, segment
from control.vision.sfra import SfraDetection, SfraParams, sfra, svm_fra
from control.vision.tracking import TrackedDetector

__all__ = [
    "FEATURE_NAMES",
    "FEATURE_VERSION",
    "LABEL_SETS",
    "Blob",
    "ColourClass",
    "Detection",
    "DetectorParams",
    "ModelError",
    "OrientationEstimate",
    "SfraDetection",
    "SfraParams",
    "ShapeClassifier",
    "ShapeDetector",
    "TrackedDetector",
    "blobs_from_masks",
    "boundary_points",
    "detect",
    "estimate_orientation_minarearect",
    "estimate_orientation_moments",
    "estimate_orientation_projection",
    "find_blobs",
    "largest_object_mask",
    "modification_rule",
    "projection_width",
    "segment",
    "sfra",
    "shape_features",
    "svm_fra",
]
