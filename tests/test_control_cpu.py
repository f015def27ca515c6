"""The control thread on a CPU of its own (hil/run/control_cpu.py): the kernel's unbound work confined to that CPU
and the process's other threads moved off it for the block, everything given back after it, one bench at a
time, a mask left by a killed run restored by the next one, the refusals, and a lockstep run's start line.

The block's own tests write a stand-in cpumask file; the start-line test and the killed-run test touch the real
one only through runs that restore it, and check that they did."""

from __future__ import annotations

import dataclasses
import fcntl
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from hil.run import run_bench
from hil.run.config import load_bench, load_scenario
from hil.run.control_cpu import (
    WORKQUEUE_CPUMASK,
    control_cpu_pinned,
    format_cpumask,
    parse_cpumask,
)
from hil.tools.campaign_bench import run_one
from hil.tools.campaign_run import Run
from hil.tools.fault_campaign import scenario_text
from recordings.reader import read_recording

_MINE = os.sched_getaffinity(0)
_TWO_CPUS = pytest.mark.skipif(len(_MINE) < 2, reason="pinning the control thread apart needs two CPUs")
_REAL = os.access(WORKQUEUE_CPUMASK, os.W_OK) and len(_MINE) >= 2
_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    """A stand-in for the kernel's cpumask (every CPU of this process) and a lock file."""
    mask = tmp_path / "cpumask"
    mask.write_text(format_cpumask(_MINE) + "\n")
    return mask, tmp_path / "control-cpu.lock"


@pytest.fixture
def waiting_thread() -> Iterator[threading.Thread]:
    """A thread of the process (a recorder's writer, say) that waits until the test ends."""
    done = threading.Event()
    t = threading.Thread(target=done.wait, daemon=True)
    t.start()
    yield t
    done.set()
    t.join()


def test_a_cpumask_is_read_and_written_as_the_kernel_prints_it() -> None:
    assert parse_cpumask("3\n") == {0, 1}
    assert parse_cpumask("00000001,00000003") == {0, 1, 32}
    assert format_cpumask({0}) == "1"
    assert format_cpumask({0, 1, 32}) == "1,00000003"
    assert parse_cpumask(format_cpumask({5, 40, 70})) == {5, 40, 70}
    with pytest.raises(ValueError, match="not a CPU bitmap: 'zz'"):
        parse_cpumask("zz")


@_TWO_CPUS
def test_the_control_thread_and_unbound_work_share_one_cpu_and_the_rest_get_the_others(
        files: tuple[Path, Path], waiting_thread: threading.Thread) -> None:
    mask, lock = files
    control = min(_MINE)
    workers = _MINE - {control}
    worker_tid = waiting_thread.native_id
    assert worker_tid is not None
    with control_cpu_pinned(str(mask), str(lock)) as got:
        assert got.startswith(f"control on CPU {control} with the kernel's unbound work, workers on CPU ")
        assert parse_cpumask(mask.read_text()) == {control}
        assert os.sched_getaffinity(0) == {control}
        assert os.sched_getaffinity(worker_tid) == workers
        assert parse_cpumask(lock.read_text()) == _MINE  # what to give back, should this process die here
        started = threading.Thread(target=lambda: None)  # a thread started inside inherits the control CPU
        started.start()
        started.join()
        stays, stays_done = threading.Event(), threading.Event()  # ... and one that outlives the block gets
        lasting = threading.Thread(target=lambda: (stays.set(), stays_done.wait()), daemon=True)  # the caller's
        lasting.start()  # CPUs back after it
        stays.wait()
        assert lasting.native_id is not None and os.sched_getaffinity(lasting.native_id) == {control}
    assert parse_cpumask(mask.read_text()) == _MINE
    assert os.sched_getaffinity(0) == _MINE and os.sched_getaffinity(worker_tid) == _MINE
    assert os.sched_getaffinity(lasting.native_id) == _MINE
    stays_done.set()
    lasting.join()
    assert lock.read_text() == ""


@_TWO_CPUS
def test_the_control_cpu_is_one_the_kernel_lets_unbound_work_use(files: tuple[Path, Path]) -> None:
    mask, lock = files
    housekeeping = max(_MINE)  # say the lower CPUs are isolated (isolcpus): unbound work runs on the highest
    mask.write_text(format_cpumask({housekeeping}))
    with control_cpu_pinned(str(mask), str(lock)) as got:
        assert got.startswith(f"control on CPU {housekeeping} ")
        assert os.sched_getaffinity(0) == {housekeeping}
    assert parse_cpumask(mask.read_text()) == {housekeeping}


@_TWO_CPUS
def test_a_second_bench_runs_unpinned_while_one_holds_it(files: tuple[Path, Path]) -> None:
    mask, lock = files
    fd = os.open(lock, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # another bench (its own open file) holds it
        with control_cpu_pinned(str(mask), str(lock)) as got:
            assert got == f"control CPU not pinned (another bench holds it: {lock})"
            assert parse_cpumask(mask.read_text()) == _MINE and os.sched_getaffinity(0) == _MINE
    finally:
        os.close(fd)


_HOLD_AND_WAIT = """
import sys, time
from hil.run.control_cpu import control_cpu_pinned
with control_cpu_pinned(sys.argv[1], sys.argv[2]) as got:
    print(got, flush=True)
    time.sleep(60)
"""


def _killed_while_holding(mask: str, lock: str) -> str:
    """Run a process that pins (mask, lock), SIGKILL it while it holds them; what it said it got."""
    proc = subprocess.Popen([sys.executable, "-c", _HOLD_AND_WAIT, mask, lock], stdout=subprocess.PIPE, text=True,
                            cwd=_ROOT, env={**os.environ, "PYTHONPATH": str(_ROOT)})
    try:
        assert proc.stdout is not None
        got = proc.stdout.readline().strip()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    return got


@_TWO_CPUS
def test_a_mask_left_by_a_killed_run_is_given_back_by_the_next_run(files: tuple[Path, Path]) -> None:
    mask, lock = files
    control = min(_MINE)
    assert _killed_while_holding(str(mask), str(lock)).startswith(f"control on CPU {control} ")
    assert parse_cpumask(mask.read_text()) == {control}  # SIGKILL: nothing could restore it
    assert parse_cpumask(lock.read_text()) == _MINE
    with control_cpu_pinned(str(mask), str(lock)) as got:
        assert got.startswith(f"control on CPU {control} ")
        assert parse_cpumask(lock.read_text()) == _MINE  # still the mask from before the killed run
    assert parse_cpumask(mask.read_text()) == _MINE and lock.read_text() == ""


@_TWO_CPUS
def test_a_lock_file_that_holds_no_mask_is_not_given_to_the_kernel(files: tuple[Path, Path]) -> None:
    mask, lock = files
    lock.write_text("\x00garbage")  # say a disk error
    with control_cpu_pinned(str(mask), str(lock)) as got:
        assert got.startswith("control on CPU ")
        assert parse_cpumask(lock.read_text()) == _MINE
    assert parse_cpumask(mask.read_text()) == _MINE and lock.read_text() == ""


@pytest.mark.skipif(not _REAL, reason=f"writing {WORKQUEUE_CPUMASK} needs root and two CPUs")
def test_the_real_mask_left_by_a_killed_run_is_given_back(tmp_path: Path) -> None:
    before = Path(WORKQUEUE_CPUMASK).read_text()
    lock = tmp_path / "control-cpu.lock"
    assert _killed_while_holding(WORKQUEUE_CPUMASK, str(lock)).startswith("control on CPU ")
    try:
        assert parse_cpumask(Path(WORKQUEUE_CPUMASK).read_text()) == {min(_MINE & parse_cpumask(before))}
    finally:
        with control_cpu_pinned(WORKQUEUE_CPUMASK, str(lock)):
            pass
    assert Path(WORKQUEUE_CPUMASK).read_text() == before


def test_one_cpu_leaves_the_threads_as_they_were(files: tuple[Path, Path]) -> None:
    mask, lock = files
    one = min(_MINE)
    os.sched_setaffinity(0, {one})
    try:
        with control_cpu_pinned(str(mask), str(lock)) as got:
            assert got.startswith(f"control CPU not pinned (the run may use CPU {one} and unbound work CPU ")
            assert parse_cpumask(mask.read_text()) == _MINE
    finally:
        os.sched_setaffinity(0, _MINE)


def test_an_unreadable_or_foreign_mask_is_left_alone(tmp_path: Path) -> None:
    lock = str(tmp_path / "lock")
    with control_cpu_pinned(str(tmp_path / "missing"), lock) as got:
        assert got == f"control CPU not pinned ({tmp_path / 'missing'}: No such file or directory)"
    (tmp_path / "mask").write_text("not a mask")
    with control_cpu_pinned(str(tmp_path / "mask"), lock) as got:
        assert got == f"control CPU not pinned ({tmp_path / 'mask'}: not a CPU bitmap: 'not a mask')"
    assert (tmp_path / "mask").read_text() == "not a mask"


_READ_ONLY_BITMAP = "/sys/devices/system/cpu/cpu0/topology/package_cpus"
"""A CPU bitmap the kernel prints and refuses to take, even from root: the refusal a run meets without root."""


@pytest.mark.skipif(not os.path.exists(_READ_ONLY_BITMAP) or len(_MINE) < 2, reason=f"needs {_READ_ONLY_BITMAP}")
def test_a_mask_the_kernel_refuses_leaves_the_threads_and_says_why(tmp_path: Path) -> None:
    lock = tmp_path / "lock"
    before = Path(_READ_ONLY_BITMAP).read_text()
    with control_cpu_pinned(_READ_ONLY_BITMAP, str(lock)) as got:
        assert got == f"control CPU not pinned ({_READ_ONLY_BITMAP}: Permission denied; run as root)"
        assert os.sched_getaffinity(0) == _MINE
    assert Path(_READ_ONLY_BITMAP).read_text() == before
    assert lock.read_text() == ""  # nothing to give back: nothing was changed


def _start_line(out: Path) -> str:
    lines = [e.message.message for e in read_recording(out).messages["/events"]]
    return next(line for line in lines if line.startswith("run start:"))


@pytest.mark.timeout(120)
def test_a_lockstep_run_says_where_its_control_thread_ran_and_gives_the_cpus_back(tmp_path: Path) -> None:
    before = Path(WORKQUEUE_CPUMASK).read_text() if os.path.exists(WORKQUEUE_CPUMASK) else None
    scenario = dataclasses.replace(load_scenario(), max_periods=5)  # the start line is all this needs
    for pin, clock in ((True, False), (False, False), (True, True)):
        bench = dataclasses.replace(load_bench(), pin_control_cpu=pin)
        out = tmp_path / f"pin-{pin}-{clock}.mcap"
        run_bench(bench, scenario, out, realtime=clock)
        line = _start_line(out)
        if pin and not clock:  # (another bench on this machine may hold it meanwhile: that is said too)
            held_elsewhere = "control CPU not pinned (another bench holds it: " in line
            assert ("control on CPU " if _REAL else "control CPU not pinned (") in line or held_elsewhere
        else:  # turned off, or on the wall clock (the module says why)
            assert "control" not in line.split("clock ")[1]
        assert os.sched_getaffinity(0) == _MINE
        if before is not None:
            assert Path(WORKQUEUE_CPUMASK).read_text() == before


@pytest.mark.timeout(120)
def test_a_campaign_run_beside_others_leaves_its_control_cpu_unpinned(tmp_path: Path) -> None:
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(scenario_text(1).replace("[scenario]\n", "[scenario]\nmax_periods = 5\n"))
    for alone in (True, False):
        out = tmp_path / f"alone-{alone}.mcap"
        run_one(Run(seed=0, fault="none", scenario=str(scenario), bench=None, plan=None, recording=str(out),
                    alone=alone))
        line = _start_line(out)
        assert ("control" in line.split("clock ")[1]) is alone


def test_the_built_in_bench_files_pin_it_and_the_key_reads_false(tmp_path: Path) -> None:
    assert load_bench().pin_control_cpu is True
    text = load_bench().path.read_text().replace("pin_control_cpu = true", "pin_control_cpu = false")
    (tmp_path / "bench.toml").write_text(text)
    assert load_bench(tmp_path / "bench.toml").pin_control_cpu is False

