"""`hil train-shapes` and `hil orient`: the vision's SVM shape model and its orientation estimators."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil train-shapes` and `hil orient`."""
    train = sub.add_parser("train-shapes", help="train the SVM shape classifier on rendered work cells")
    train.add_argument("--out", type=Path, metavar="PATH",
                       help="model file (default: ~/.cache/visual-servo-hil/shapes-LABELS-v2.model)")
    train.add_argument("--seed", type=int, default=0, help="seed of the scenes (0)")
    train.add_argument("--scenes", type=int, default=60, metavar="N", help="training scenes, 3 views each (60)")
    train.add_argument("--labels", choices=["tsai", "pan"], default="tsai",
                       help="tsai: sphere/cube/round_hole/square_hole; pan: circle/square/triangle/cross (tsai)")
    train.set_defaults(func=_train)

    orient = sub.add_parser("orient", help="orientation of the largest object in each image (Tsai Sec. III)")
    orient.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG, ...)")
    orient.add_argument("--method", choices=["projection", "moments", "minarearect"], default="projection",
                        help="estimator (projection: Tsai eqs. 1-5)")
    orient.add_argument("--shape", choices=["square", "rectangle", "polygon"], default="square",
                        help="square: [-45, 45] deg (eq. 5); rectangle: (-90, 90]; polygon: modulo --symmetry-deg")
    orient.add_argument("--symmetry-deg", type=float, metavar="DEG", help="a polygon's symmetry, e.g. 45 (180)")
    orient.add_argument("--json", action="store_true", help="one JSON object per image")
    orient.set_defaults(func=_orient)


def _train(args: Any) -> int:
    from hil.tools.train_shapes import train_shapes

    return train_shapes(args.out, args.seed, args.scenes, args.labels)


def _orient(args: Any) -> int:
    from hil.tools.orient import run_orient

    return run_orient(args.images, args.method, args.shape, args.json, args.symmetry_deg)
