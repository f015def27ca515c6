"""`hil calibrate`: the bench's calibration procedures, one sub-command module each (camera, hand-eye,
reference-pixel), each writing its result into the bench file."""

from __future__ import annotations

from importlib import import_module
from typing import Any

#: the procedures' modules, in the order `hil calibrate --help` lists them
PROCEDURES = ("calibrate_camera", "calibrate_hand_eye", "calibrate_reference_pixel")


def add_parser(sub: Any) -> None:
    """Register `hil calibrate` and its procedures."""
    calibrate = sub.add_parser("calibrate", help="calibrate a bench with the bench itself: camera intrinsics, "
                                                 "the gripper camera's mount (hand-eye), the reference pixel")
    procedures = calibrate.add_subparsers(dest="procedure", metavar="PROCEDURE", required=True,
                                          parser_class=type(calibrate))
    for name in PROCEDURES:
        import_module(f"hil.cli.{name}").add_parser(procedures)
