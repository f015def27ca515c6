"""The campaign's table: one row per run, written as CSV (always) and Parquet (when pyarrow is there),
and the aggregate printed at the end (`aggregate`).

Columns (a contract: a later `hil report` and outside tooling read them, in this order):

    seed               int    the run's seed (`hil run --seed`)
    fault              str    the fault plan's name (its file's stem), "none" without --faults
    status             str    ok (success), failed (ran, did not succeed), crashed (the run raised or its
                              process died), hung (no result within --timeout: killed)
    success            bool   the summary's `success` (false unless ok)
    objects_placed     int    the summary's; empty for a crashed or hung run (and a servo job)
    objects_total      int    the summary's; empty likewise
    sim_time_s         float  simulated time of the run [s] (the summary's); empty likewise
    time_per_object_s  float  sim_time_s / objects_placed [simulated s per placed object]; empty
                              when nothing was placed
    periods            int    control periods run (the summary's); empty likewise
    wall_time_s        float  wall time of the run [s]: the runner call in its worker (bench set-up,
                              run and teardown, not the queueing); for a hung run the time until
                              it was killed, for a run whose process died the time until then
    first_fault        str    "device: cause (period N)" of the summary's first fault, else empty
    error              str    crashed / hung: the one-line error, else empty
    recording          str    the run's MCAP (absolute path), empty if none was left
    replay             str    the command that opens it: `hil replay PATH` (`hil replay --recover PATH`
                              for a crashed or hung run's partial recording)

In the CSV a bool is `true`/`false` and a missing value an empty cell; the Parquet file has the same
columns with their types (nullable). Rows are ordered by fault (the order of --faults) then seed.
"""

from __future__ import annotations

import csv
import io
import math
import shlex
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from hil.tools.campaign_run import Outcome, Run

STATUSES = ("ok", "failed", "crashed", "hung")
Z_95 = 1.959963984540054
"""The standard normal quantile of 97.5 %: a two-sided 95 % interval."""
PERCENTILES = (50, 90, 99)


@dataclass
class Row:
    """One run of the campaign (the table's columns, see the module docstring)."""

    seed: int
    fault: str
    status: str
    success: bool
    objects_placed: int | None = None
    objects_total: int | None = None
    sim_time_s: float | None = None
    time_per_object_s: float | None = None
    periods: int | None = None
    wall_time_s: float = 0.0
    first_fault: str = ""
    error: str = ""
    recording: str = ""
    replay: str = ""


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(Row))
_INTS = {"seed", "objects_placed", "objects_total", "periods"}
_FLOATS = {"sim_time_s", "time_per_object_s", "wall_time_s"}
_BOOLS = {"success"}


def row_from_outcome(run: Run, outcome: Outcome, recording: str) -> Row:
    """The row of one run's outcome; `recording` is the MCAP the row names ("" if none was left)."""
    summary = outcome.summary
    if summary is None:
        status = outcome.status if outcome.status in ("crashed", "hung") else "crashed"
        return Row(seed=run.seed, fault=run.fault, status=status, success=False,
                   wall_time_s=round(outcome.wall_time_s, 3), error=outcome.error or status, recording=recording)
    placed, total = summary.get("objects_placed"), summary.get("objects_total")
    sim = summary.get("sim_time_s")
    faults = summary.get("faults") or []
    first = faults[0] if faults else None
    success = bool(summary.get("success"))
    return Row(seed=run.seed, fault=run.fault, status="ok" if success else "failed", success=success,
               objects_placed=placed, objects_total=total, sim_time_s=sim,
               time_per_object_s=round(sim / placed, 6) if sim is not None and placed else None,
               periods=summary.get("periods"), wall_time_s=round(outcome.wall_time_s, 3),
               first_fault="" if first is None else f"{first['device']}: {first['cause']} (period {first['period']})",
               recording=recording)


def replay_command(row: Row) -> str:
    """`hil replay PATH` for the row's recording (`--recover` for a run that never closed it); "" if none."""
    if not row.recording:
        return ""
    recover = "--recover " if row.status in ("crashed", "hung") else ""
    return f"hil replay {recover}{shlex.quote(row.recording)}"


def row_to_record(row: Row) -> dict[str, Any]:
    """The row as a JSON object."""
    return asdict(row)


def row_from_record(record: dict[str, Any]) -> Row:
    """A row from its JSON object (unknown keys ignored, missing ones defaulted)."""
    known = {k: v for k, v in record.items() if k in COLUMNS}
    return Row(**known)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def csv_text(rows: Iterable[Row]) -> str:
    """The CSV table (header, then one line per row)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(getattr(row, c)) for c in COLUMNS])
    return buffer.getvalue()


def _typed(column: str, text: str) -> Any:
    if text == "" and column not in ("fault", "status", "first_fault", "error", "recording", "replay"):
        return None
    if column in _INTS:
        return int(text)
    if column in _FLOATS:
        return float(text)
    if column in _BOOLS:
        return text == "true"
    return text


def read_csv(path: Path) -> list[Row]:
    """The rows of a campaign CSV, typed back."""
    with Path(path).open(newline="") as fh:
        return [Row(**{c: _typed(c, line[c]) for c in COLUMNS}) for line in csv.DictReader(fh)]


def parquet_bytes(rows: Sequence[Row]) -> bytes | None:
    """The Parquet table, or None when pyarrow is not installed."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    types = {c: pa.int64() if c in _INTS else pa.float64() if c in _FLOATS else pa.bool_() if c in _BOOLS
             else pa.string() for c in COLUMNS}
    schema = pa.schema([pa.field(c, types[c], nullable=True) for c in COLUMNS])
    table = pa.Table.from_pylist([row_to_record(r) for r in rows], schema=schema)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def wilson_interval(successes: int, runs: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % by default); (0, 1) for no runs. Unlike the
    normal approximation it stays inside [0, 1] and is not empty at 0 or all successes."""
    if runs <= 0:
        return 0.0, 1.0
    p = successes / runs
    z2 = z * z
    denominator = 1.0 + z2 / runs
    centre = (p + z2 / (2 * runs)) / denominator
    half = z * math.sqrt(p * (1 - p) / runs + z2 / (4 * runs * runs)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class Aggregate:
    """The campaign in figures: counts by status, the success rate and its 95 % Wilson interval, the
    percentiles of simulated time per placed object, per fault, and the failing runs (its JSON form is
    what `hil campaign --json` writes)."""

    runs: int
    counts: dict[str, int]
    success_rate: float | None
    success_ci95: tuple[float, float]
    time_per_object_s: dict[str, float | None]
    timed_runs: int
    by_fault: dict[str, dict[str, Any]] = field(default_factory=dict)
    failing: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the aggregate."""
        out = asdict(self)
        out["success_ci95"] = list(self.success_ci95)
        out["time_per_object"] = "simulated seconds of the run divided by its objects placed (runs with one placed)"
        return out

    def lines(self) -> list[str]:
        """The printed aggregate."""
        counts = ", ".join(f"{self.counts[s]} {s}" for s in STATUSES)
        out = [f"runs: {self.runs} ({counts})"]
        ok = self.counts["ok"]
        lo, hi = self.success_ci95
        rate = "-" if self.success_rate is None else f"{100 * self.success_rate:.1f} %"
        out.append(f"success rate: {rate} ({ok}/{self.runs}), "
                   f"95 % Wilson interval [{100 * lo:.1f} %, {100 * hi:.1f} %]")
        t = self.time_per_object_s
        if self.timed_runs:
            figures = ", ".join(f"p{q} {t[f'p{q}']:.2f}" for q in PERCENTILES)
            out.append(f"time per placed object (simulated s = run sim_time_s / objects_placed, "
                       f"{self.timed_runs} runs): {figures}")
        else:
            out.append("time per placed object: no run placed an object")
        if len(self.by_fault) > 1:
            for name, figures in self.by_fault.items():
                lo, hi = figures["success_ci95"]
                out.append(f"  fault {name}: {figures['ok']}/{figures['runs']} ok, 95 % interval "
                           f"[{100 * lo:.1f} %, {100 * hi:.1f} %], time per object p50 "
                           + ("-" if figures["time_per_object_p50_s"] is None
                              else f"{figures['time_per_object_p50_s']:.2f} s"))
        if self.failing:
            out.append(f"failing runs ({len(self.failing)}):")
            for f in self.failing:
                why = f["error"] or f["first_fault"] or f"{f['objects_placed']}/{f['objects_total']} placed"
                out.append(f"  seed {f['seed']} fault {f['fault']}: {f['status']} ({why}): {f['replay'] or '-'}")
        return out


def _percentiles(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {f"p{q}": None for q in PERCENTILES}
    return {f"p{q}": round(float(np.percentile(values, q)), 4) for q in PERCENTILES}


def aggregate(rows: Sequence[Row]) -> Aggregate:
    """The aggregate of the rows (see `Aggregate`)."""
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES}
    times = [r.time_per_object_s for r in rows if r.time_per_object_s is not None]
    by_fault: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r.fault for r in rows):
        mine = [r for r in rows if r.fault == name]
        ok = sum(r.status == "ok" for r in mine)
        mine_times = [r.time_per_object_s for r in mine if r.time_per_object_s is not None]
        by_fault[name] = {"runs": len(mine), "ok": ok, "success_rate": ok / len(mine),
                          "success_ci95": list(wilson_interval(ok, len(mine))),
                          "time_per_object_p50_s": _percentiles(mine_times)["p50"]}
    failing = [{"seed": r.seed, "fault": r.fault, "status": r.status, "error": r.error, "first_fault": r.first_fault,
                "objects_placed": r.objects_placed, "objects_total": r.objects_total, "replay": r.replay}
               for r in rows if r.status != "ok"]
    return Aggregate(runs=len(rows), counts=counts, success_rate=counts["ok"] / len(rows) if rows else None,
                     success_ci95=wilson_interval(counts["ok"], len(rows)), time_per_object_s=_percentiles(times),
                     timed_runs=len(times), by_fault=by_fault, failing=failing)
