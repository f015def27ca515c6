"""A real-time run's threads on SCHED_FIFO (hil/run/realtime_priority.py), and the fallback when refused."""

from __future__ import annotations

import os
import threading
import time

import pytest

from hil.run.realtime_priority import (
    CONTROL_PRIORITY,
    REALTIME_SWITCH_INTERVAL_S,
    RT_PRIORITY,
    lower_this_thread,
    lower_worker_threads,
    raise_control_thread,
    realtime_priority,
    switch_interval,
)
from sim_backends.pty_server import DEVICE_PRIORITY
from sim_backends.pulse_card import PulseCardEmulator

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no real-time scheduler here")


def _policy_in_thread() -> tuple[int, int]:
    """The scheduling policy and priority a thread started now gets."""
    seen: list[tuple[int, int]] = []
    t = threading.Thread(target=lambda: seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)))
    t.start()
    t.join()
    return seen[0]


def _can_fifo() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(not _can_fifo(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_a_realtime_run_puts_its_threads_on_fifo_the_device_and_control_threads_above_the_rest() -> None:
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    with realtime_priority() as got:
        assert got == f"SCHED_FIFO {RT_PRIORITY}"
        assert _policy_in_thread() == (os.SCHED_FIFO, RT_PRIORITY)  # threads started now inherit it
        with PulseCardEmulator(n_axes=1) as emu:  # an emulated device's server thread raises itself
            assert emu._thread is not None
            tid = emu._thread.native_id
            for _ in range(100):  # the thread raises itself as it starts serving
                if os.sched_getparam(tid).sched_priority == DEVICE_PRIORITY:
                    break
                time.sleep(0.01)
            assert (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority) == (os.SCHED_FIFO,
                                                                                            DEVICE_PRIORITY)
        assert raise_control_thread()
        assert os.sched_getparam(0).sched_priority == CONTROL_PRIORITY
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before  # restored


def _policy(tid: int) -> tuple[int, int]:
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


@pytest.mark.skipif(not _can_fifo(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_when_the_loop_starts_the_workers_go_to_the_normal_scheduler_and_the_device_and_control_keep_fifo() -> None:
    release = threading.Event()
    with realtime_priority():
        worker = threading.Thread(target=release.wait, name="camera worker")  # a grabber, vision, the recorder
        worker.start()
        try:
            with PulseCardEmulator(n_axes=1) as emu:
                assert emu._thread is not None and emu._thread.native_id is not None and worker.native_id
                device = emu._thread.native_id
                for _ in range(100):
                    if os.sched_getparam(device).sched_priority == DEVICE_PRIORITY:
                        break
                    time.sleep(0.01)
                assert _policy(worker.native_id) == (os.SCHED_FIFO, RT_PRIORITY)
                assert raise_control_thread()
                assert lower_worker_threads() >= 1
                assert _policy(worker.native_id) == (os.SCHED_OTHER, 0)
                assert _policy(device) == (os.SCHED_FIFO, DEVICE_PRIORITY)
                assert _policy(0) == (os.SCHED_FIFO, CONTROL_PRIORITY)
                # a worker the control thread starts later inherits its priority until it lowers itself
                seen: list[tuple[int, int]] = []

                def later() -> None:
                    inherited = _policy(0)
                    lower_this_thread()
                    seen.extend([inherited, _policy(0)])

                t = threading.Thread(target=later)
                t.start()
                t.join()
                assert seen == [(os.SCHED_FIFO, CONTROL_PRIORITY), (os.SCHED_OTHER, 0)]
        finally:
            release.set()
            worker.join()


def test_a_refused_real_time_scheduler_runs_at_normal_priority_and_says_why(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with realtime_priority() as got:
        assert got.startswith("normal priority (SCHED_FIFO refused: Operation not permitted; run as root")
        assert os.sched_getscheduler(0) != os.SCHED_FIFO
        assert not raise_control_thread()
        assert lower_worker_threads() == 0


def test_the_switch_interval_is_shortened_for_the_block_and_restored() -> None:
    import sys

    before = sys.getswitchinterval()
    with switch_interval(REALTIME_SWITCH_INTERVAL_S):
        assert sys.getswitchinterval() == pytest.approx(REALTIME_SWITCH_INTERVAL_S)
    assert sys.getswitchinterval() == before
