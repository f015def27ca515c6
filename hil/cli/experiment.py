"""`hil experiment`: reproduce one of the papers' experiments (hil/experiments/), print its table,
whether each of the paper's claims is reproduced, and where the plot went."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `hil experiment`."""
    exp = sub.add_parser("experiment", help="reproduce a figure of the papers and check its claims")
    exp.add_argument("name", nargs="?", metavar="NAME", help="the experiment, e.g. fig11 (see --list)")
    exp.add_argument("--list", action="store_true", help="list the experiments and their titles")
    exp.add_argument("--out", type=Path, default=Path("experiments"), metavar="DIR",
                     help="where the plot goes (experiments/)")
    exp.add_argument("--quick", action="store_true", help="fewer views or runs: a smoke test")
    exp.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the random views (0)")
    exp.add_argument("--json", action="store_true",
                     help="one JSON object (name, title, figures, claims, plot) instead of the table")
    exp.set_defaults(func=_experiment)


def _experiment(args: Any) -> int:
    import json

    from control.vision.classifier import ModelError
    from hil.experiments import EXPERIMENTS, PlotUnavailable, UnknownExperiment, experiment_title, run_experiment

    if args.list:
        for name in EXPERIMENTS:
            print(f"{name:<8} {experiment_title(name)}")
        return 0
    if args.name is None:
        print(f"hil experiment: name an experiment ({', '.join(EXPERIMENTS)}) or use --list", file=sys.stderr)
        return 2
    if args.seed < 0:
        print(f"hil experiment: --seed {args.seed} is not a seed (an integer >= 0)", file=sys.stderr)
        return 2
    try:
        result = run_experiment(args.name, args.out, quick=args.quick, seed=args.seed, progress=sys.stderr)
    except UnknownExperiment as exc:
        print(f"hil experiment: {exc}", file=sys.stderr)
        return 2
    except PlotUnavailable as exc:
        if exc.table is not None:
            print(exc.table, file=sys.stderr if args.json else sys.stdout)
        print(f"hil experiment: {exc}", file=sys.stderr)
        return 1
    except (ModelError, OSError, RuntimeError) as exc:
        print(f"hil experiment {args.name}: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({"name": result.name, "title": result.title, "figures": result.figures,
                          "claims": [{"text": c.text, "holds": c.holds} for c in result.claims],
                          "plot": str(result.plot)}))
    else:
        print(result.table)
        for claim in result.claims:
            print(f"claim: {claim.text}: {'reproduced' if claim.holds else 'NOT reproduced'}")
        print(f"plot: {result.plot}")
    return 0 if result.reproduced else 1
