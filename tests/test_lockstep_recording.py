"""A lockstep run's recording is complete whatever the machine's load: its control thread has no deadline to
miss, so it waits for room in the recorder's queue (hil/run/assembly.py, LOCKSTEP_RECORDING_WAIT_S) where the
wall clock would drop and count (tests/test_recordings.py)."""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path

import pytest

import hil.run.assembly as assembly
from hil.run import run_bench
from hil.run.config import load_bench, load_scenario
from recordings import Recorder
from recordings.encoding import MessageEncoder
from recordings.reader import read_recording


@pytest.mark.timeout(120)
def test_a_lockstep_run_whose_writer_falls_behind_loses_nothing(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A writer on a loaded CPU (here slowed, its queue made small): the lockstep run waits, nothing is lost."""
    slow_image = MessageEncoder.image

    def slowed(self: MessageEncoder, topic: str, t_ns: int, image: object) -> tuple[int, bytes]:
        time.sleep(0.005)  # a writer on a loaded CPU
        return slow_image(self, topic, t_ns, image)

    monkeypatch.setattr(MessageEncoder, "image", slowed)
    monkeypatch.setattr(assembly, "Recorder", functools.partial(Recorder, queue_size=16))
    scenario = dataclasses.replace(load_scenario(), max_periods=90)
    out = tmp_path / "behind.mcap"
    result = run_bench(load_bench(), scenario, out, realtime=False)
    recording = read_recording(out)
    assert recording.summary["lost_total"] == "0"
    assert len(recording.messages["/joints/measured"]) == result.periods
    assert len(recording.messages["/camera/gripper/image"]) == len(range(0, result.periods, 3))
