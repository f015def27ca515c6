"""The CPUs kept from halting while a bench runs (hil/run/cpu_wakeup.py): the kernel's CPU latency request held
for the block and dropped after it, the fallback when the device refuses, and a run's start line saying which."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

from hil.run import run_bench
from hil.run.config import load_bench, load_scenario
from hil.run.cpu_wakeup import CPU_LATENCY_DEVICE, cpu_wakeup_held, current_cpu_latency_us
from recordings.reader import read_recording

_CAN_HOLD = os.access(CPU_LATENCY_DEVICE, os.W_OK)


@pytest.mark.skipif(not _CAN_HOLD, reason=f"holding {CPU_LATENCY_DEVICE} needs root or write access")
def test_the_request_is_held_for_the_block_and_dropped_after_it() -> None:
    before = current_cpu_latency_us()
    assert before is not None
    with cpu_wakeup_held() as got:
        assert got == "CPU wake-up held at 0 us"
        assert current_cpu_latency_us() == 0
    assert current_cpu_latency_us() == before  # closing the device ends the request


@pytest.mark.skipif(not _CAN_HOLD, reason=f"holding {CPU_LATENCY_DEVICE} needs root or write access")
def test_a_looser_bound_is_held_as_asked_when_nothing_stricter_is() -> None:
    before = current_cpu_latency_us()
    assert before is not None
    with cpu_wakeup_held(max_latency_us=min(50, before)) as got:
        assert got == f"CPU wake-up held at {min(50, before)} us"
        assert current_cpu_latency_us() == min(50, before)


def test_a_device_that_cannot_be_opened_leaves_the_cpus_as_they_were(tmp_path: Path) -> None:
    ran = []
    with cpu_wakeup_held(device=str(tmp_path / "missing")) as got:
        ran.append(True)
    assert ran == [True]
    assert got.startswith(f"CPU wake-up not held ({tmp_path / 'missing'}: No such file or directory")
    assert "run as root or grant write access" in got
    with cpu_wakeup_held(device=str(tmp_path)) as got:  # a directory: opened for writing, refused
        assert got.startswith("CPU wake-up not held (") and "Is a directory" in got
    assert current_cpu_latency_us(str(tmp_path / "missing")) is None


def test_a_negative_bound_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 0 us, got -1"), cpu_wakeup_held(-1):
        pass


def _start_line(tmp_path: Path, hold: bool) -> str:
    bench = dataclasses.replace(load_bench(), hold_cpu_wakeup=hold)
    scenario = dataclasses.replace(load_scenario(), max_periods=5)  # the start line is all this needs
    out = tmp_path / f"hold-{hold}.mcap"
    run_bench(bench, scenario, out, realtime=False)
    lines = [e.message.message for e in read_recording(out).messages["/events"]]
    return next(line for line in lines if line.startswith("run start:"))


@pytest.mark.timeout(120)
def test_a_run_says_whether_it_held_the_cpus_and_a_bench_file_can_turn_it_off(tmp_path: Path) -> None:
    held = _start_line(tmp_path, True)
    expected = "CPU wake-up held at 0 us" if _CAN_HOLD else "CPU wake-up not held ("
    assert f"clock lockstep ({expected}" in held
    assert "CPU wake-up" not in _start_line(tmp_path, False)


def test_the_built_in_bench_files_hold_it_and_the_key_reads_false(tmp_path: Path) -> None:
    assert load_bench().hold_cpu_wakeup is True
    text = load_bench().path.read_text().replace("hold_cpu_wakeup = true", "hold_cpu_wakeup = false")
    (tmp_path / "bench.toml").write_text(text)
    assert load_bench(tmp_path / "bench.toml").hold_cpu_wakeup is False
