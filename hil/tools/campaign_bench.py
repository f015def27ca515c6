"""The default runner of `hil campaign`: one lockstep `hil run` on the emulated bench, its summary.

`run_one(run)` is `hil run SCENARIO --bench BENCH --seed SEED --faults PLAN --out RECORDING` without
the printing: the same `load_bench`, `load_scenario`, `load_fault_plan` and `run_bench`, in lockstep
(`realtime=False`, whatever the bench file's clock), the campaign seed as the run's seed (a scenario
with `workcell = "random"` gets one layout per seed). A run beside others on its machine (`Run.alone`
false) leaves its control CPU unpinned. The whole run is imported when this module is,
so a campaign worker pays for the imports once, before its first run's deadline starts.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from hil.run.assembly import run_bench
from hil.run.config import load_bench, load_scenario
from hil.run.fault_plan import load_fault_plan
from hil.tools.campaign_run import Run


def run_one(run: Run) -> dict[str, Any]:
    """One run of the campaign on the real bench path; its summary JSON (`RunResult.summary()`)."""
    bench = load_bench(run.bench)
    if not run.alone:  # other benches run beside it: the scheduler keeps the CPUs (hil/run/control_cpu.py)
        bench = dataclasses.replace(bench, pin_control_cpu=False)
    scenario = load_scenario(run.scenario)
    plan = None if run.plan is None else load_fault_plan(run.plan)
    result = run_bench(bench, scenario, Path(run.recording), seed=run.seed, realtime=False, progress=None, plan=plan)
    return result.summary()
