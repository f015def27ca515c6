"""The experiments' plots: a line plot and a grouped bar chart, written as PNG.

matplotlib is optional (`pip install 'visual-servo-hil[plots]'`) and imported inside the
functions; without it they raise PlotUnavailable. The figures are drawn on matplotlib's Agg
canvas (no pyplot, no global backend switch) at a fixed size and dpi, so every PNG is
`SIZE_PX` pixels, and without the "Software" PNG text chunk, so the same data give the same file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

FIGSIZE_IN: tuple[float, float] = (6.4, 4.0)
DPI = 100
SIZE_PX: tuple[int, int] = (round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI))
"""(width, height) [px] of every plot."""
MISSING = "matplotlib is not installed: pip install 'visual-servo-hil[plots]'"


class PlotUnavailable(RuntimeError):
    """matplotlib is missing (the message is one line); `table` is the experiment's table, if any."""

    def __init__(self, message: str = MISSING, table: str | None = None) -> None:
        super().__init__(message)
        self.table = table


def _figure() -> tuple[Any, Any]:
    """A fixed-size Agg figure and its one axes."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotUnavailable() from None
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(figure)
    return figure, figure.add_subplot()


def _save(figure: Any, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, format="png", dpi=DPI, metadata={"Software": None})
    return path


def line_plot(path: Path, x: Sequence[float], series: Mapping[str, Sequence[float]], *, title: str = "",
              xlabel: str = "", ylabel: str = "", logy: bool = False) -> Path:
    """One line per named series over `x`, written to `path` (PNG); returns the path."""
    figure, ax = _figure()
    for name, ys in series.items():
        if len(ys) != len(x):
            raise ValueError(f"series {name!r} has {len(ys)} values for {len(x)} x values")
        ax.plot(list(x), list(ys), label=name, linewidth=1.5)
    if logy:
        ax.set_yscale("log")
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
    ax.grid(True, alpha=0.3)
    if len(series) > 1:
        ax.legend()
    return _save(figure, path)


def bar_chart(path: Path, groups: Sequence[str], series: Mapping[str, Sequence[float]], *, title: str = "",
              ylabel: str = "", ylim: tuple[float, float] | None = None, value_format: str = "{:.2f}") -> Path:
    """Grouped bars: one group per entry of `groups` on the x axis, one bar per named series in
    each group (series[name][i] is its value in group i), each bar labelled with its value."""
    figure, ax = _figure()
    n = max(1, len(series))
    width = 0.8 / n
    for k, (name, values) in enumerate(series.items()):
        if len(values) != len(groups):
            raise ValueError(f"series {name!r} has {len(values)} values for {len(groups)} groups")
        offsets = [i - 0.4 + (k + 0.5) * width for i in range(len(groups))]
        bars = ax.bar(offsets, list(values), width, label=name)
        ax.bar_label(bars, labels=[value_format.format(v) for v in values], padding=2, fontsize=8)
    ax.set_xticks(range(len(groups)), list(groups))
    ax.set(title=title, ylabel=ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(True, axis="y", alpha=0.3)
    if len(series) > 1:
        ax.legend(loc="upper center", ncols=len(series))
    return _save(figure, path)


__all__ = ["DPI", "FIGSIZE_IN", "MISSING", "SIZE_PX", "PlotUnavailable", "bar_chart", "line_plot"]
