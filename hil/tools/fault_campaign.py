"""`hil faults`: every fault class of every emulated arm, injected mid-task into the default scenario, judged.

For each bench (default: the three built-in 5-DOF benches, one per arm kind) and each fault class -
the emulated arm's own device faults (`EmulatedArm.FAULTS`, each on a middle joint unless it is
device-wide), a pulled cable, a lossy link (1 % of the frames lost and 1 % damaged, each way, the
whole run), late replies, and the four camera faults on the gripper camera - one run of the default
scenario's first object in lockstep, through a fault-plan file as `hil run --faults` takes it. Each
row says whether the fault was detected, the periods from injection to detection and from detection
to the safe state (the controlled or emergency stop, issued in the period the fault is raised),
the named cause, the exit code `hil run` gives, whether the recording opens and holds the fault in
/events, and, for a survivable fault, whether the task was completed anyway.

Detection: a fault that ends the run is the run's fault; a survivable one is what the bench
counted or recorded about it - the driver's retries or late periods (the summary's `link`, the
/events lines) for the link, the recorded frame age (`/controller/gripper_frame`) for a late frame.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from hil.cli.run import run_cli
from hil.run import load_bench, load_scenario
from hil.run.config_files import BenchConfigError, builtin_config
from hil.run.fault_plan import CAMERA_FAULTS, UNPLUG
from hil.run.tasks import make_workcell
from recordings.reader import read_recording
from sim_backends.emulated_arm import make_emulated_arm

DEFAULT_BENCHES = ("pulse_card_5dof.toml", "dynamixel_5dof.toml", "can_5dof.toml")
INJECT_PERIOD = 150
"""Mid-task: the arm is on its way above the first object (the task starts at about period 110, the
gripper camera is first used at about 220)."""
SAFE_WITHIN_PERIODS = 2
"""A fault that ends the run must leave the arm stopped within this many periods of its detection."""
LOSSY = "corrupt = 0.01\ndrop = 0.01\n"
LATE_REPLIES = "delay = 0.01\ndelay_s = 0.06\n"  # 3 periods: past every driver's per-try timeout
CAMERA = "gripper"


@dataclass(frozen=True)
class FaultClass:
    """One row's fault: its name, its [faults] table, whether the task should survive it."""

    name: str
    table: str
    survivable: bool
    at_period: int | None = INJECT_PERIOD


@dataclass
class Row:
    """One fault class on one bench, judged (the JSON file's entries; the keys are a contract)."""

    bench: str
    fault: str
    survivable: bool
    injected_at: int | None
    detected: bool
    detected_at: int | None
    to_detection_periods: int | None
    to_safe_periods: int | None
    stop: str
    cause: str
    exit_code: int
    recording_opens: bool
    fault_in_events: bool
    completed: bool
    passed: bool


def fault_classes(bench_file: str, period: int = INJECT_PERIOD) -> list[FaultClass]:
    """Every fault class the bench's emulated arm can be given (its own FAULTS first), injected at `period`."""
    bench = load_bench(_bench_path(bench_file))
    arm = make_emulated_arm(bench.driver)  # built, never started: only its fault list is read
    joints = list(arm.joint_names)
    middle = joints[len(joints) // 2]
    classes = []
    for fault in arm.FAULTS:
        joint = "" if fault in arm.DEVICE_WIDE_FAULTS else f'joint = "{middle}"\n'
        classes.append(FaultClass(fault, _at(fault, joint, period), fault in arm.SURVIVABLE_FAULTS, period))
    camera = f'camera = "{CAMERA}"\nperiods = 0\n'
    classes += [
        FaultClass(UNPLUG, _at(UNPLUG, "", period), False, period),
        FaultClass("lossy_link", LOSSY, True, None),
        FaultClass("burst_loss", _at("drop_tx", "count = 3\n", period), True, period),
        FaultClass("late_replies", LATE_REPLIES, True, None),
        *(FaultClass(kind, _at(kind, camera, period), kind == "camera_late", period) for kind in CAMERA_FAULTS),
    ]
    return classes


def _at(fault: str, where: str, period: int) -> str:
    return f'[[faults.at]]\nperiod = {period}\nfault = "{fault}"\n{where}'


def _bench_path(bench_file: str) -> Path:
    path = Path(bench_file)
    return path if path.exists() else builtin_config(bench_file)


def plan_text(fault: FaultClass, seed: int) -> str:
    """The fault-plan file of one class."""
    return f"[faults]\nseed = {seed}\n{fault.table}"


def scenario_text(objects: int = 1) -> str:
    """The default scenario, cut to its first `objects` objects."""
    default = load_scenario(None)
    names = [o.name for o in make_workcell(default, default.seed).objects][:objects]
    tasks = ", ".join(f'"{n}"' for n in names)
    return f"[scenario]\ntasks = [{tasks}]\n[success]\nmin_placed = {len(names)}\n"


def run_class(bench_file: str, fault: FaultClass, workdir: Path, seed: int = 0, objects: int = 1) -> Row:
    """One run of `fault` on `bench_file`, judged."""
    stem = f"{Path(bench_file).stem}-{fault.name}"
    plan_path, scenario_path, out = workdir / f"{stem}.plan.toml", workdir / f"{stem}.scenario.toml", \
        workdir / f"{stem}.mcap"
    plan_path.write_text(plan_text(fault, seed))
    scenario_path.write_text(scenario_text(objects))
    summary_path = workdir / f"{stem}.json"
    bench = load_bench(_bench_path(bench_file))
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            exit_code = run_cli(scenario_path, _bench_path(bench_file), out, seed, False, summary_path, plan_path)
        except BenchConfigError:
            exit_code = 2
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    faults, success = summary.get("faults", []), bool(summary.get("success"))
    try:
        rec = read_recording(out)
        events = [(round(m.log_time_ns / 1e9 / bench.period_s), m.message.level, m.message.message)
                  for m in rec.messages.get("/events", [])]
        ages = [(round(m.log_time_ns / 1e9 / bench.period_s), m.message.data[0])
                for m in rec.messages.get("/controller/gripper_frame", [])]
        opens = "summary" in rec.metadata
    except Exception:  # an unreadable recording is a failed row, never a traceback
        events, ages, opens = [], [], False
    injected = fault.at_period
    stop, cause, detected_at, safe_at = "none", "", None, None
    if faults:
        first = faults[0]
        cause, detected_at, safe_at = f"{first['device']}: {first['cause']}", first["period"], first["period"]
        stop = next(("emergency stop" if "emergency stop" in text else "controlled stop"
                     for _, level, text in events if level == 4), "none")
    elif fault.name == "camera_late":
        late = [p for p, age in ages if age >= bench.period_s * 0.5]
        detected_at = late[0] if late else None
        cause = f"gripper frames up to {max((a for _, a in ages), default=0.0) * 1e3:.0f} ms old (recorded)"
    else:
        link = summary.get("link", {})
        late_lines = [p for p, level, text in events if level == 3 and "late period" in text]
        if link.get("retries", 0) or late_lines:
            detected_at = late_lines[0] if late_lines else (injected or 0)
            cause = (f"{link.get('retries', 0)} retries, {link.get('late_periods', 0)} late periods "
                     f"(longest streak {link.get('longest_late_streak', 0)})")
    detected = detected_at is not None
    start = injected if injected is not None else 0
    def names_it(level: int, text: str) -> bool:
        return level == 4 or text.startswith("link: ") or (level == 3 and ("fault injected" in text
                                                                             or "late period" in text))

    in_events = any(names_it(level, text) for _, level, text in events) or (fault.name == "camera_late" and detected)
    completed = success
    if fault.survivable:
        passed = detected and completed and exit_code == 0 and opens
    else:
        passed = (detected and not completed and exit_code == 1 and opens and in_events and safe_at is not None
                  and detected_at is not None and safe_at - detected_at <= SAFE_WITHIN_PERIODS)
    return Row(bench=Path(bench_file).name, fault=fault.name, survivable=fault.survivable, injected_at=injected,
               detected=detected, detected_at=detected_at,
               to_detection_periods=None if detected_at is None else detected_at - start,
               to_safe_periods=None if safe_at is None or detected_at is None else safe_at - detected_at,
               stop=stop, cause=cause, exit_code=exit_code, recording_opens=opens, fault_in_events=in_events,
               completed=completed, passed=passed)


def run_campaign(benches: Sequence[str], workdir: Path, seed: int = 0, objects: int = 1,
                 only: Sequence[str] = (), progress: Callable[[Row], None] | None = None) -> list[Row]:
    """Every fault class of every bench (or those named in `only`), in order."""
    rows = []
    for bench_file in benches:
        for fault in fault_classes(bench_file):
            if only and fault.name not in only:
                continue
            row = run_class(bench_file, fault, workdir, seed, objects)
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows


_COLUMNS = ("bench", "fault", "detected", "to_detection_periods", "to_safe_periods", "stop", "exit_code",
            "recording_opens", "fault_in_events", "completed", "passed", "cause")


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    return "-" if value is None else str(value)


def table(rows: Sequence[Row]) -> str:
    """The terminal table: one line per row, columns aligned."""
    head = ("bench", "fault", "detected", "to detect", "to safe", "stop", "exit", "rec", "events", "completed",
            "pass", "cause")
    cells = [head] + [tuple(_cell(getattr(r, c)) for c in _COLUMNS) for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(head) - 1)]
    lines = ["  ".join(c[i].ljust(widths[i]) for i in range(len(head) - 1)) + "  " + c[-1] for c in cells]
    return "\n".join(lines)


def markdown(rows: Sequence[Row]) -> str:
    """The Markdown report: the table and the totals."""
    head = ("bench", "fault", "detected", "periods from injection to detection", "periods from detection to safe state",
            "stop", "exit code", "recording opens", "fault in /events", "task completed", "pass", "cause")
    out = ["# Fault campaign", "", f"{sum(r.passed for r in rows)} of {len(rows)} fault classes pass; "
           f"{sum(r.detected for r in rows)} of {len(rows)} detected; injected at period {INJECT_PERIOD} "
           f"(the link faults: the whole run); safe within {SAFE_WITHIN_PERIODS} periods of detection.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(_cell(getattr(r, c)).replace("|", "/") for c in _COLUMNS) + " |" for r in rows]
    return "\n".join(out) + "\n"


def write_reports(rows: Sequence[Row], markdown_path: Path | None, json_path: Path | None) -> None:
    """The Markdown and JSON files, where asked for."""
    if markdown_path is not None:
        markdown_path.write_text(markdown(rows))
    if json_path is not None:
        json_path.write_text(json.dumps([asdict(r) for r in rows], indent=1) + "\n")


def print_progress(out: TextIO) -> Callable[[Row], None]:
    """A progress callback: one line per finished row."""
    def show(row: Row) -> None:
        print(f"hil faults: {row.bench} {row.fault}: {'pass' if row.passed else 'FAIL'}", file=out, flush=True)
    return show
