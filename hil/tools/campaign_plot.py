"""The campaign's plot (DIR/campaign.png): each run's status by seed and fault plan, and the histogram of
simulated time per placed object.

matplotlib is optional (`pip install 'visual-servo-hil[plots]'`): without it `plot_campaign` raises
`PlotUnavailable` (the message is the one line to print). Drawn on matplotlib's Agg canvas (no
pyplot, no global backend switch), without the PNG "Software" chunk, so the same rows give the same file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hil.experiments.plotting import MISSING, PlotUnavailable
from hil.tools.campaign_store import write_atomic
from hil.tools.campaign_table import STATUSES, Row

COLOURS = {"ok": "tab:green", "failed": "tab:orange", "crashed": "tab:red", "hung": "tab:purple"}
FIGSIZE_IN = (10.0, 4.2)
DPI = 100

__all__ = ["MISSING", "PlotUnavailable", "plot_campaign"]


def plot_campaign(rows: Sequence[Row], path: Path) -> Path:
    """Write the campaign's PNG to `path` (atomically); returns the path. PlotUnavailable without matplotlib."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator
    except ImportError:
        raise PlotUnavailable() from None
    import io

    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(figure)
    by_seed, histogram = figure.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    faults = list(dict.fromkeys(r.fault for r in rows))
    for status in STATUSES:
        mine = [r for r in rows if r.status == status]
        if mine:
            by_seed.scatter([r.seed for r in mine], [faults.index(r.fault) for r in mine], marker="s",
                            s=max(4.0, min(40.0, 4000.0 / max(1, len(rows)))), color=COLOURS[status],
                            label=f"{status} ({len(mine)})", linewidths=0)
    by_seed.set_yticks(range(len(faults)), faults)
    by_seed.set_ylim(-0.6, len(faults) - 0.4)
    by_seed.set(title="run status by seed", xlabel="seed (the run's --seed)", ylabel="fault plan")
    if rows:
        by_seed.legend(loc="upper right", fontsize=8)
    series = {f: [r.time_per_object_s for r in rows if r.fault == f and r.time_per_object_s is not None]
              for f in faults}
    series = {f: v for f, v in series.items() if v}
    if series:
        histogram.hist(list(series.values()), bins=min(30, max(5, sum(map(len, series.values())) // 3)),
                       stacked=True, label=[f"fault {f} ({len(v)} runs)" for f, v in series.items()])
        histogram.legend(fontsize=8)
    else:
        histogram.text(0.5, 0.5, "no run placed an object", ha="center", va="center", transform=histogram.transAxes)
    histogram.set(title="time per placed object", xlabel="simulated time per placed object [s]",
                  ylabel="runs")
    by_seed.xaxis.set_major_locator(MaxNLocator(integer=True))
    histogram.yaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in (by_seed, histogram):
        ax.grid(True, alpha=0.3)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    write_atomic(Path(path), buffer.getvalue())
    return Path(path)
