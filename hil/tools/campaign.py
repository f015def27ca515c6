"""`hil campaign`: one scenario run on the emulated bench for every seed (and every fault plan), resumable.

`run_campaign(spec, out_dir, workers)` runs `spec.scenario` on `spec.bench` once per seed of
`spec.seeds` and per fault plan of `spec.faults` (none: every run's fault is "none"), each the real
lockstep `hil run` (hil/tools/campaign_bench.py), in persistent worker processes on this machine
(hil/tools/campaign_pool.py) or as Ray tasks (hil/tools/campaign_ray.py), and records each run's
summary, recording and table row under `out_dir` (layout: hil/tools/campaign_store.py). Then it
rebuilds the table from every recorded run (CSV and Parquet, columns: hil/tools/campaign_table.py),
the aggregate (`aggregate.json`) and the plot (`campaign.png`, hil/tools/campaign_plot.py).

Resume: a run whose row is recorded in `out_dir` is not run again; a campaign stopped at any point
(Ctrl-C, SIGTERM, killed) is resumed by the same call, and one of another scenario, bench, fault
plans or runner is refused (`CampaignError`). The seeds may differ between calls: the table is that
of the seeds asked for this time, all read from the recorded rows.

A run that raises, or whose process dies, is a crashed row; one that gives no result within
`spec.timeout_s` (default: `default_timeout`) is killed and is a hung row; the campaign goes on.

Where runs execute, and why: each in a child process, so that a segfault or a hang is killed and
recorded instead of taking the campaign with it. A fresh interpreter importing the bench takes
2.6-4.3 s here (median 3.5 s, `benchmarks/campaign.py: import_overhead_s`) against about 5 s for a
one-object run and 70 s for the 8-object one, so the workers are persistent: each imports once and
runs many seeds, and the parent kills and replaces a worker whose run passes its deadline (details:
campaign_pool.py). On Ray each run is one task and the driver writes what the task returns, so DIR
need not be shared with the cluster (campaign_ray.py). Runs are lockstep whatever the bench file's
clock, on emulated benches only (a physical arm cannot be run many times at once).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

from hil.run.config_files import builtin_config
from hil.tools.campaign_run import (
    DEFAULT_RUNNER,
    CampaignError,
    Outcome,
    Run,
    RunnerRef,
    resolve_runner,
    runner_name,
)
from hil.tools.campaign_store import CampaignStore, Identity, write_atomic
from hil.tools.campaign_table import Aggregate, Row, aggregate, csv_text, parquet_bytes, row_from_outcome
from hil.tools.number_ranges import format_ranges

NO_FAULT = "none"
STARTUP_MARGIN_S = 120.0
"""Part of the default per-run limit that is not the run: bench set-up, and training the shape model if
none is cached (about a minute, once)."""
SLOWEST_SPEED = 0.5
"""The default limit lets a run reach its scenario's max_periods at half real time (lockstep runs 3x)."""
_SEED_SPEC = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")
_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


def parse_seeds(text: str) -> tuple[int, ...]:
    """The seeds of a list such as "0-999", "7" or "0-4,10,12-13" (ranges inclusive), ascending, each once;
    ValueError (one line) for anything else."""
    seeds: set[int] = set()
    for part in str(text).split(","):
        match = _SEED_SPEC.match(part)
        if match is None:
            raise ValueError(f"{text!r} is not a seed list (examples: 0-999, 7, 0-4,10,12-13)")
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        if last < first:
            raise ValueError(f"{text!r}: the range {first}-{last} runs backwards")
        seeds.update(range(first, last + 1))
    return tuple(sorted(seeds))


def default_timeout(scenario: Path | None, bench: Path | None) -> float:
    """The default per-run wall-time limit [s]: STARTUP_MARGIN_S plus the scenario's whole run
    (max_periods x the bench's period) at SLOWEST_SPEED."""
    from hil.run.config import load_bench, load_scenario

    sc, b = load_scenario(scenario), load_bench(bench)
    return STARTUP_MARGIN_S + sc.max_periods * b.period_s / SLOWEST_SPEED


@dataclass(frozen=True)
class CampaignSpec:
    """What to run: a scenario file, a bench file (None: the built-in default), the seeds, the fault plan
    files (empty: no fault, named "none"), and the per-run wall-time limit (None: `default_timeout`)."""

    scenario: Path
    seeds: tuple[int, ...]
    bench: Path | None = None
    faults: tuple[Path, ...] = ()
    timeout_s: float | None = None


@dataclass
class CampaignResult:
    """A finished campaign: its rows (the table), the aggregate, what ran now and what was recorded before,
    and the files written."""

    out_dir: Path
    rows: list[Row]
    aggregate: Aggregate
    ran: int
    resumed: int
    timeout_s: float
    files: dict[str, Path] = field(default_factory=dict)
    plot_note: str = ""

    @property
    def exit_code(self) -> int:
        """0 when every run succeeded, 1 otherwise."""
        return 0 if self.rows and all(r.status == "ok" for r in self.rows) else 1


class Progress(Protocol):
    """What a campaign tells as it goes: the number of runs and those already recorded, then each row."""

    def started(self, total: int, recorded: int) -> None: ...

    def finished(self, row: Row) -> None: ...


def fault_names(plans: Sequence[Path]) -> list[tuple[str, Path | None]]:
    """(name, plan file) of each fault plan: its file's stem ([none] without plans); CampaignError for two
    plans of one name or a plan called "none"."""
    if not plans:
        return [(NO_FAULT, None)]
    named: list[tuple[str, Path | None]] = []
    for plan in plans:
        name = _NAME.sub("_", Path(plan).stem) or "plan"
        if name == NO_FAULT:
            raise CampaignError(f"--faults {plan}: the name {NO_FAULT!r} is the no-fault runs'; rename the file")
        if any(name == other for other, _ in named):
            raise CampaignError(f"--faults {plan}: two fault plans named {name!r} (the file's stem names its runs)")
        named.append((name, Path(plan)))
    return named


def check_inputs(spec: CampaignSpec) -> float:
    """Load the scenario, bench and fault plans as `hil run` would, and check each plan against the bench's
    emulated arm (BenchConfigError, one line, if any is bad: before any run, not in every run); refuse a
    physical bench; the per-run limit [s]."""
    from hil.run.config import load_bench, load_scenario
    from hil.run.fault_plan import load_fault_plan
    from sim_backends.emulated_arm import make_emulated_arm

    load_scenario(spec.scenario)
    bench = load_bench(spec.bench)
    if not bench.emulated:
        raise CampaignError(f"--bench {bench.path}: a {bench.kind} bench; a campaign runs emulated benches only")
    arm = make_emulated_arm(bench.driver)  # built, never started: only its faults and joints are read
    for plan in spec.faults:
        load_fault_plan(plan).check(arm.FAULTS, list(arm.joint_names))
    if not spec.seeds:
        raise CampaignError("no seeds to run")
    if any(s < 0 for s in spec.seeds):
        raise CampaignError("seeds must be >= 0")
    timeout = default_timeout(spec.scenario, spec.bench) if spec.timeout_s is None else spec.timeout_s
    if not timeout > 0:
        raise CampaignError(f"--timeout {timeout:g}: must be > 0 s")
    return timeout


def plan_runs(spec: CampaignSpec, store: CampaignStore) -> list[Run]:
    """Every run of the campaign, by fault plan then seed."""
    return [Run(seed=seed, fault=name, scenario=str(Path(spec.scenario).resolve()),
                bench=None if spec.bench is None else str(Path(spec.bench).resolve()),
                plan=None if plan is None else str(plan.resolve()),
                recording=str(store.recording_path(name, seed).resolve()))
            for name, plan in fault_names(spec.faults) for seed in spec.seeds]


def seeds_text(seeds: Sequence[int]) -> str:
    """The seeds as a list of ranges ("0-4,10,12-13")."""
    return format_ranges(seeds, ",")


def run_campaign(spec: CampaignSpec, out_dir: Path, workers: int | None = None, ray_address: str | None = None,
                 runner: RunnerRef = DEFAULT_RUNNER, progress: Progress | None = None) -> CampaignResult:
    """Run (or resume) the campaign into `out_dir`: `workers` processes here (None: the CPUs), or Ray tasks
    (`ray_address`: "local" to start a local Ray, else a cluster's address); the table, aggregate and plot
    of every recorded run. KeyboardInterrupt stops it (the table of what was recorded is still written)."""
    timeout = check_inputs(spec)
    if workers is not None and workers < 1:
        raise CampaignError(f"--workers {workers}: must be >= 1")
    resolve_runner(runner)  # a runner that cannot be loaded is refused here, not in every worker
    if ray_address is not None:  # without Ray, or with a cluster nobody answers for: one line, before DIR is made
        from hil.tools.campaign_ray import LOCAL, import_ray, unreachable

        import_ray()
        why = "" if ray_address == LOCAL else unreachable(ray_address)
        if why:
            raise CampaignError(f"--ray {ray_address}: cannot connect ({why})")
    store = CampaignStore(Path(out_dir))
    bench_file = Path(spec.bench) if spec.bench is not None else _default_bench()
    identity = Identity(Path(spec.scenario), bench_file, tuple(fault_names(spec.faults)), runner_name(runner))
    store.open(identity, seeds_text(spec.seeds))
    runs = plan_runs(spec, store)
    store.prepare(runs)
    todo = [r for r in runs if store.read_row(r) is None]
    side_by_side = ray_address is not None or min(workers or os.cpu_count() or 1, len(todo)) > 1
    todo = [replace(r, alone=False) for r in todo] if side_by_side else todo
    if progress is not None:
        progress.started(len(runs), len(runs) - len(todo))

    def commit(run: Run, outcome: Outcome) -> None:
        summary = outcome.summary
        if summary is not None:
            summary = {**summary, "recording": run.recording}
        has_recording = outcome.recording_bytes is not None or Path(run.recording).exists()
        row = row_from_outcome(run, outcome, run.recording if has_recording else "")
        store.record(run, row, summary, outcome.recording_bytes)
        if progress is not None:
            shown = store.read_row(run)
            progress.finished(shown if shown is not None else row)

    try:
        if ray_address is not None:
            from hil.tools.campaign_ray import execute_ray

            execute_ray(todo, runner, workers, timeout, commit, ray_address)
        else:
            from hil.tools.campaign_pool import execute_pool

            execute_pool(todo, runner, workers or os.cpu_count() or 1, timeout, commit, store.log_dir())
    finally:
        rows = [row for row in (store.read_row(r) for r in runs) if row is not None]
        files = write_tables(store.root, rows)
    agg = aggregate(rows)
    write_atomic(store.root / "aggregate.json", json.dumps(agg.to_json(), indent=1) + "\n")
    files["aggregate"] = store.root / "aggregate.json"
    from hil.tools.campaign_plot import PlotUnavailable, plot_campaign

    note = ""
    try:
        files["plot"] = plot_campaign(rows, store.root / "campaign.png")
    except PlotUnavailable as exc:
        note = f"plot skipped: {exc}"
    return CampaignResult(out_dir=store.root, rows=rows, aggregate=agg, ran=len(todo),
                          resumed=len(runs) - len(todo), timeout_s=timeout, files=files, plot_note=note)


def _default_bench() -> Path:
    from hil.run.builtin_files import DEFAULT_BENCH_FILE

    return builtin_config(DEFAULT_BENCH_FILE)


def write_tables(root: Path, rows: Sequence[Row]) -> dict[str, Path]:
    """campaign.csv (always) and campaign.parquet (with pyarrow) in `root`; the files written."""
    files = {"csv": root / "campaign.csv"}
    write_atomic(files["csv"], csv_text(rows))
    data = parquet_bytes(rows)
    if data is not None:
        files["parquet"] = root / "campaign.parquet"
        write_atomic(files["parquet"], data)
    return files

