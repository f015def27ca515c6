"""The papers' reproducible experiments, chosen by name (`hil experiment NAME`).

Each experiment is a function `run(out_dir, *, quick, seed, progress) -> ExperimentResult` in
its own module, imported only when it runs (as control/controllers/registry.py does with the
controllers), next to a module-level `TITLE`. It measures on the emulated bench, prints
nothing itself (progress lines go to `progress`), writes its plot into `out_dir` and says for
each of the paper's claims it tests whether the measurement reproduces it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import TextIO

from hil.experiments.plotting import PlotUnavailable

#: name -> "module:function" of every experiment, in the order `hil experiment --list` shows them
EXPERIMENTS: dict[str, str] = {
    "fig11": "hil.experiments.fig11:run",
    "fig14": "hil.experiments.fig14:run",
    "fig16": "hil.experiments.fig16:run",
    "fig17": "hil.experiments.fig17:run",
}


class UnknownExperiment(ValueError):
    """No experiment of that name (the message, one line, lists the known ones)."""


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims and whether this run's measurement reproduces it."""

    text: str
    holds: bool


@dataclass(frozen=True)
class ExperimentResult:
    """What an experiment measured: the printed table, the PNG written, the headline numbers
    (JSON-able: str -> int or float) and the paper's claims checked against them."""

    name: str
    title: str
    table: str
    plot: Path
    figures: dict[str, float]
    claims: tuple[Claim, ...]

    @property
    def reproduced(self) -> bool:
        """True when every claim holds."""
        return all(c.holds for c in self.claims)


def _target(name: str) -> tuple[str, str]:
    if name not in EXPERIMENTS:
        raise UnknownExperiment(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    module, _, attr = EXPERIMENTS[name].partition(":")
    return module, attr


def experiment_title(name: str) -> str:
    """The experiment's one-line title (its module's `TITLE`)."""
    module, _attr = _target(name)
    return str(import_module(module).TITLE)


def run_experiment(name: str, out_dir: Path, *, quick: bool = False, seed: int = 0,
                   progress: TextIO | None = None) -> ExperimentResult:
    """Run the experiment `name`, its plot written into `out_dir` (created if missing).

    Raises UnknownExperiment for a name not in EXPERIMENTS, and PlotUnavailable (with the
    experiment's table in `.table`) when matplotlib is not installed.
    """
    module, attr = _target(name)
    run: Callable[..., ExperimentResult] = getattr(import_module(module), attr)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return run(out_dir, quick=quick, seed=seed, progress=progress)


def finish(name: str, title: str, table: str, figures: dict[str, float], claims: tuple[Claim, ...],
           draw: Callable[[], Path]) -> ExperimentResult:
    """The result of an experiment whose plot `draw` writes; a PlotUnavailable it raises carries the table."""
    try:
        plot = draw()
    except PlotUnavailable as exc:
        exc.table = table
        raise
    return ExperimentResult(name, title, table, plot, figures, claims)


__all__ = ["EXPERIMENTS", "Claim", "ExperimentResult", "PlotUnavailable", "UnknownExperiment", "experiment_title",
           "finish", "run_experiment"]
