"""control.vision: pure image algorithms (arrays in, arrays out)."""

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

__all__ = [
    "OrientationEstimate",
    "boundary_points",
    "estimate_orientation_minarearect",
    "estimate_orientation_moments",
    "estimate_orientation_projection",
    "largest_object_mask",
    "modification_rule",
    "projection_width",
]
