"""Every fault class, through `hil run --faults PLAN.toml` (the campaign's `run_class`), on the arm that has it.

The arms' own device faults are injected at period 20 (the arm on its way to the ready pose: the
shortest run that shows detection and the stop); the faults every arm shares (unplug, the lossy link,
late replies, the camera faults) on the pulse-card bench. `hil faults` injects them all mid-task on all
three arms (its figures are in the stop notes); this is the same judge, at the fewest periods.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.tools.fault_campaign import DEFAULT_BENCHES, Row, fault_classes, markdown, run_class

SHARED = ("unplug", "lossy_link", "burst_loss", "late_replies", "camera_frozen", "camera_black", "camera_lost",
          "camera_late")
ELSEWHERE = ("lossy_link",)  # through a scenario's [faults] table: tests/test_fault_plan.py
EARLY = 20
CASES = [(bench, f) for bench in DEFAULT_BENCHES for f in fault_classes(bench, EARLY)
         if (f.name not in SHARED or bench == DEFAULT_BENCHES[0]) and f.name not in ELSEWHERE]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("bench", "fault"), CASES, ids=[f"{Path(b).stem}-{f.name}" for b, f in CASES])
def test_each_fault_class_is_detected_and_stopped_safely_or_survived(tmp_path: Path, bench: str, fault) -> None:
    row = run_class(bench, fault, tmp_path)
    assert row.passed, row
    assert row.detected and row.recording_opens and row.exit_code == (0 if fault.survivable else 1)
    if fault.survivable:
        assert row.completed and row.stop == "none"
    else:
        assert row.to_safe_periods == 0 and row.stop in ("controlled stop", "emergency stop"), row
        assert row.fault_in_events and row.cause
        assert row.to_detection_periods is not None and row.to_detection_periods >= 0


def test_the_campaign_reports_a_table_markdown_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hil faults` on one class: the table, the totals line, the two files, exit 0 when every row passes."""
    md, js = tmp_path / "faults.md", tmp_path / "faults.json"
    code = main(["faults", "--bench", DEFAULT_BENCHES[0], "--only", "stall", "--markdown", str(md),
                 "--json", str(js)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "hil faults: 1 of 1 fault classes pass, 1 of 1 detected" in out
    [entry] = json.loads(js.read_text())
    assert set(entry) == set(Row.__dataclass_fields__) and entry["fault"] == "stall" and entry["passed"]
    assert "| pulse_card_5dof.toml | stall | yes |" in md.read_text()
    assert markdown([]).startswith("# Fault campaign")


def test_a_bench_the_campaign_cannot_read_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["faults", "--bench", str(tmp_path / "nope.toml"), "--list"])
    assert code == 2 and "nope.toml" in capsys.readouterr().err
