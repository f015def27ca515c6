"""`hil train fcmac|cmac RUN.mcap... --out MODEL`: a learned servo controller from recorded servo runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil train fcmac` and `hil train cmac`."""
    train = sub.add_parser("train", help="train the FCMAC-T-S or the CMAC servo controller on recorded servo runs")
    kinds = train.add_subparsers(dest="kind", metavar="MODEL", required=True)
    for kind, what in (("fcmac", "Pan's FCMAC-T-S (eqs. 13-24)"), ("cmac", "the classical CMAC baseline")):
        p = kinds.add_parser(kind, help=f"{what} from (feature error -> joint step) pairs")
        p.add_argument("recordings", nargs="+", type=Path, metavar="RUN.mcap",
                       help="servo runs (e.g. `hil run hil/configs/pan_servo.toml --bench hil/configs/can_ra605.toml`)")
        p.add_argument("--out", type=Path, required=True, metavar="MODEL", help="the model file to write")
        p.add_argument("--epochs", type=int, default=40, metavar="N", help="training epochs (40)")
        p.add_argument("--seed", type=int, default=0, help="seed of the hash and the sample order (0)")
        p.set_defaults(func=_train)


def _train(args: Any) -> int:
    from hil.tools.train_servo import run_train

    return run_train(args.kind, args.recordings, args.out, args.epochs, args.seed)
