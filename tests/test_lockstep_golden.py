"""Lockstep runs are bit-identical to the ones recorded before the bench was reshaped (issue 11).

Seeds 0-2 on both built-in benches: every float of the recorded measured, commanded and target
joint trajectories (sha256) and the summary must match tests/data/lockstep_golden.json. The
seed changes the synthetic cameras' noise; on the default work cell the vision is insensitive
to it, so the three seeds of a bench give the same run (and the fixture shows it).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from lockstep_golden import BENCH_FILES, GOLDEN, SEEDS, fingerprint

_golden = json.loads(GOLDEN.read_text())


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("bench_file", BENCH_FILES)
def test_lockstep_run_is_bit_identical_to_the_recorded_one(bench_file: str, seed: int, tmp_path: Path) -> None:
    want = _golden[f"{bench_file}/{seed}"]
    got = fingerprint(bench_file, seed, tmp_path)
    assert got["summary"] == want["summary"]
    assert got["final_measured"] == want["final_measured"]
    assert got["digests"] == want["digests"]
