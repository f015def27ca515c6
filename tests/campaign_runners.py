"""Runners for tests/test_campaign.py: fast stand-ins for the real run, and runs that raise, hang or die.

Each is a module-level function a campaign worker (or a Ray task) imports by "campaign_runners:NAME".
The stand-ins return a summary shaped like `RunResult.summary()` and write a small file where the
recording goes, so that the campaign's bookkeeping (resume, rows, recordings) is tested without
spending seconds per run. `counting` logs each start and finish to DIR/starts.log and blocks on seed 1
while the file $CAMPAIGN_BLOCK exists (the run an interruption catches in progress; a worker process
inherits the variable).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from hil.tools.campaign_run import Run

HANG_S = 120.0


def fake(run: Run) -> dict[str, Any]:
    """A successful one-object run in no time: seed s takes 10 + s simulated seconds."""
    Path(run.recording).write_bytes(b"stand-in recording of seed %d" % run.seed)
    sim = 10.0 + run.seed
    return {"objects_total": 1, "objects_placed": 1, "placements": [], "object_states": {}, "sim_time_s": sim,
            "wall_time_s": 0.001, "periods": round(sim / 0.02), "faults": [], "recording": run.recording,
            "success": True, "controller": "stand-in", "seed": run.seed, "clock": "lockstep"}


def faulty(run: Run) -> dict[str, Any]:
    """Seed 1 raises, seed 2 hangs, seed 3 kills its own process, seed 4 ends in a fault; the others succeed."""
    if run.seed == 1:
        raise RuntimeError(f"seed {run.seed} breaks")
    if run.seed == 2:
        Path(run.recording).write_bytes(b"the first periods")
        time.sleep(HANG_S)
    if run.seed == 3:
        os._exit(7)
    summary = fake(run)
    if run.seed == 4:
        summary.update(success=False, objects_placed=0,
                       faults=[{"device": "pulse_card", "cause": "joint 2 stalled", "period": 300}])
    return summary


def _campaign_dir(run: Run) -> Path:
    return Path(run.recording).parents[2]  # DIR/runs/<fault>/seed-0007.mcap


def counting(run: Run) -> dict[str, Any]:
    """`fake`, logging "start SEED" and "done SEED" to DIR/starts.log; seed 1 waits while $CAMPAIGN_BLOCK exists."""
    directory = _campaign_dir(run)
    with (directory / "starts.log").open("a") as log:
        log.write(f"start {run.seed}\n")
    block = os.environ.get("CAMPAIGN_BLOCK")
    while run.seed == 1 and block and Path(block).exists():
        time.sleep(0.05)
    summary = fake(run)
    with (directory / "starts.log").open("a") as log:
        log.write(f"done {run.seed}\n")
    return summary


def alone_marking(run: Run) -> dict[str, Any]:
    """`fake`, whose stand-in recording says whether the run was told it was the only bench on its machine."""
    summary = fake(run)
    Path(run.recording).write_text(f"alone={run.alone}")
    return summary
