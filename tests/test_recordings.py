"""Recordings: a synthetic session written and read back, crash salvage, queue overflow, the CLI."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from recordings import (
    ARM_FRAMES,
    CAMERAS,
    CONTROLLER_GROUPS,
    EVENTS_TOPIC,
    JOINT_TOPICS,
    TF_TOPIC,
    Recorder,
    RecordingError,
    read_recording,
    recover_recording,
)

REPO = Path(__file__).resolve().parents[1]
HIL = [sys.executable, "-m", "hil"]
RERUN = Path(sys.executable).parent / "rerun"
RATE, SECONDS, FPS = 50, 5.0, 30
PERIODS = int(RATE * SECONDS)
JOINTS = [f"joint{i}" for i in range(1, 6)]
GROUPS = {name: list(names) for name, names in CONTROLLER_GROUPS.items() if names is not None}
RUN_INFO = {"bench": "emulated_5dof", "scenario": "pick_cube", "seed": 7, "clock": "lockstep",
            "driver": {"name": "pulse_card", "device": "/dev/pts/9", "firmware": "emu-1.0"}}
ATTACHMENTS = {"bench.toml": "[driver]\nkind = \"pulse_card\"\n", "scenario.toml": "objects = [\"cube\"]\n"}


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO)}


def _frame(k: int, camera: int) -> np.ndarray:
    image = np.full((480, 640, 3), (40, 90, 40), np.uint8)
    cv2.rectangle(image, (100 + 2 * k, 100), (180 + 2 * k, 180), (0, 0, 220), -1)
    cv2.circle(image, (400, 300 - k), 30 + 10 * camera, (220, 0, 0), -1)
    return image


def _transform(angle: float, z: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0, 0.01], [s, c, 0.0, 0.02], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


@dataclass
class Session:
    path: Path
    measured: dict[int, np.ndarray] = field(default_factory=dict)
    frames: int = 0
    events: int = 0
    summary: dict[str, str] = field(default_factory=dict)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Session:
    """5 s at 50 Hz: three joint states, six internals groups, /tf; two 640x480 cameras at 30 fps; events."""
    path = tmp_path_factory.mktemp("session") / "RUN.mcap"
    out = Session(path)
    rng = np.random.default_rng(3)
    with Recorder(path, run_info=RUN_INFO, attachments=ATTACHMENTS) as rec:
        for p in range(PERIODS):
            t = p / RATE
            q = rng.uniform(-math.pi, math.pi, len(JOINTS))
            out.measured[p] = q
            rec.joint_state("commanded", p, t, JOINTS, q + 0.01, np.zeros(5))
            rec.joint_state("measured", p, t, JOINTS, q, rng.normal(size=5))
            rec.joint_state("/joints/target", p, t, JOINTS, q - 0.01)
            for group, names in GROUPS.items():
                rec.internals(group, p, t, names, rng.normal(size=len(names)))
            rec.internals("ibvs_singular_values", p, t, None, rng.uniform(size=1 + p % 6))
            links = [(ARM_FRAMES[i], ARM_FRAMES[i + 1], _transform(0.01 * p + i, 0.1)) for i in range(6)]
            links += [("world", "overhead_camera", _transform(0.0, 1.2)), ("tool", "gripper_camera", np.eye(4))]
            rec.transforms(p, t, links)
            if p == 0 or (p * FPS) // RATE != ((p - 1) * FPS) // RATE:
                rec.image("overhead", p, t, _frame(out.frames, 0))
                rec.image("/camera/gripper/image", p, t, _frame(out.frames, 1))
                out.frames += 1
            if p % 25 == 0:
                rec.log(p, t, "INFO" if p % 50 else "WARNING", "task", f"state change at period {p}")
                out.events += 1
        out.summary = rec.close({"result": "success", "objects_placed": 1})
    return out


def test_every_channel_is_read_back_with_its_count_and_rate(session: Session) -> None:
    recording = read_recording(session.path)
    assert recording.salvage is None
    expected = {topic: (PERIODS, RATE) for topic in JOINT_TOPICS.values()}
    expected |= {f"/controller/{g}": (PERIODS, RATE) for g in [*GROUPS, "ibvs_singular_values"]}
    expected |= {TF_TOPIC: (PERIODS, RATE), CAMERAS["overhead"]: (150, FPS), CAMERAS["gripper"]: (150, FPS)}
    expected[EVENTS_TOPIC] = (session.events, 2.0)
    assert recording.counts == {topic: n for topic, (n, _) in expected.items()}
    for topic, (_, rate) in expected.items():
        assert recording.rates[topic] == pytest.approx(rate, rel=0.01), topic
    assert recording.duration_s == pytest.approx((PERIODS - 1) / RATE)
    schemas = {topic: (info.schema_name, info.schema_encoding, info.message_encoding)
               for topic, info in recording.channels.items()}
    assert schemas["/joints/measured"] == ("sensor_msgs/msg/JointState", "ros2msg", "cdr")
    assert schemas["/controller/image_error"] == ("std_msgs/msg/Float64MultiArray", "ros2msg", "cdr")
    assert schemas[TF_TOPIC] == ("foxglove.FrameTransforms", "protobuf", "protobuf")
    assert schemas[CAMERAS["overhead"]] == ("foxglove.CompressedImage", "protobuf", "protobuf")
    assert schemas[EVENTS_TOPIC] == ("foxglove.Log", "protobuf", "protobuf")


def test_joint_values_times_and_sequences_are_exact(session: Session) -> None:
    recording = read_recording(session.path, topics=["/joints/measured"])
    messages = recording.messages["/joints/measured"]
    assert set(recording.messages) == {"/joints/measured"}
    assert [m.sequence for m in messages] == list(range(PERIODS))
    for m in messages:
        assert m.log_time_ns == m.publish_time_ns == round(m.sequence / RATE * 1e9)
        assert m.message.position == session.measured[m.sequence].tolist()  # exact float64
        assert list(m.message.name) == JOINTS
        assert m.message.effort == []
        assert m.message.header.frame_id == ""
        assert m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec == m.log_time_ns


def test_messages_follow_the_channel_contract(session: Session) -> None:
    recording = read_recording(session.path)
    image = recording.messages[CAMERAS["gripper"]][10]
    assert (image.message.frame_id, image.message.format) == ("gripper_camera", "jpeg")
    assert image.message.timestamp.ToNanoseconds() == image.log_time_ns
    decoded = cv2.imdecode(np.frombuffer(image.message.data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (480, 640, 3)
    assert np.abs(decoded.astype(int) - _frame(10, 1).astype(int)).mean() < 3.0
    assert recording.messages[CAMERAS["overhead"]][0].message.frame_id == "overhead_camera"

    tf = recording.messages[TF_TOPIC][40]
    pairs = [(t.parent_frame_id, t.child_frame_id) for t in tf.message.transforms]
    assert pairs == [*itertools.pairwise(ARM_FRAMES), ("world", "overhead_camera"),
                     ("tool", "gripper_camera")]
    first = tf.message.transforms[1]  # link1 -> link2: yaw 0.01 * 40 + 1 about z
    half = (0.4 + 1.0) / 2
    assert (first.rotation.x, first.rotation.y) == (0.0, 0.0)
    assert first.rotation.z == pytest.approx(math.sin(half)) and first.rotation.w == pytest.approx(math.cos(half))
    assert (first.translation.x, first.translation.y, first.translation.z) == (0.01, 0.02, 0.1)

    error = recording.messages["/controller/world_error"][5].message
    assert [(d.label, d.size, d.stride) for d in error.layout.dim] == [("e_x,e_y,e_z,norm", 4, 4)]
    assert len(error.data) == 4
    singular = recording.messages["/controller/ibvs_singular_values"]
    assert [len(m.message.data) for m in singular[:7]] == [1, 2, 3, 4, 5, 6, 1]
    assert singular[2].message.layout.dim[0].label == "0,1,2"

    events = recording.messages[EVENTS_TOPIC]
    assert [(e.message.level, e.message.name) for e in events[:2]] == [(3, "task"), (2, "task")]  # WARNING, INFO
    assert events[1].message.message == "state change at period 25" and events[1].sequence == 25


def test_run_metadata_attachments_and_summary(session: Session) -> None:
    recording = read_recording(session.path, topics=())
    run = recording.run
    assert run["bench"] == "emulated_5dof" and run["scenario"] == "pick_cube" and run["seed"] == "7"
    assert run["clock"] == "lockstep" and run["driver.name"] == "pulse_card" and run["driver.device"] == "/dev/pts/9"
    for key in ("python", "numpy", "opencv", "mcap", "visual_servo_hil"):
        assert run[f"version.{key}"], key
    assert run["start_time"].endswith("Z")
    assert {name: recording.text(name) for name in recording.attachments} == ATTACHMENTS
    summary = recording.summary
    assert summary == session.summary
    assert summary is not None
    assert summary["periods"] == str(PERIODS) and summary["lost_total"] == "0"
    assert float(summary["duration_s"]) == pytest.approx((PERIODS - 1) / RATE)
    assert summary["messages./joints/measured"] == str(PERIODS)
    assert summary["messages_total"] == str(recording.message_count)
    assert summary["result"] == "success" and summary["objects_placed"] == "1"


@pytest.mark.skipif(not RERUN.exists(), reason="no rerun CLI in the venv")
def test_rerun_reads_and_checks_the_file(session: Session) -> None:
    for command in ("info", "check"):
        done = subprocess.run([str(RERUN), "mcap", command, str(session.path)], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 0, done.stderr
    info = subprocess.run([str(RERUN), "mcap", "info", str(session.path)], capture_output=True, text=True,
                          timeout=60).stdout
    assert "foxglove.CompressedImage" in info and "sensor_msgs/msg/JointState" in info


def test_chunks_hold_at_most_chunk_seconds_of_log_time(session: Session) -> None:
    from mcap.reader import make_reader

    with open(session.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in summary.chunk_indexes]
    assert len(spans) == 5 and max(spans) < 1.0


_CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from recordings import Recorder

    rec = Recorder(sys.argv[1], run_info={"bench": "sigkill", "clock": "realtime"},
                   attachments={"bench.toml": "x = 1\\n"}, chunk_seconds=0.2)
    image = np.zeros((48, 64, 3), np.uint8)
    start, period = time.monotonic(), 0
    while True:
        t = period * 0.01
        rec.joint_state("measured", period, t, ["j1", "j2"], [float(period), 0.5])
        rec.internals("task_state", period, t, ["state_index", "periods_in_state"], [1.0, float(period)])
        if period % 3 == 0:
            rec.image("overhead", period, t, image)
        print(f"period {period}", flush=True)
        period += 1
        time.sleep(max(0.0, start + period * 0.01 - time.monotonic()))
""")
_CHUNK_PERIODS = 20  # 0.2 s chunks at 100 Hz


def test_sigkill_loses_at_most_the_last_chunk_and_recover_makes_it_whole(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True,
                            env=_env(), cwd=REPO)
    assert proc.stdout is not None
    last = -1
    try:
        for line in proc.stdout:
            last = int(line.split()[1])
            if last >= 120:
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        rest = proc.communicate(timeout=30)[0]
    last = max([last, *(int(line.split()[1]) for line in rest.splitlines() if line.startswith("period "))])
    assert proc.returncode == -signal.SIGKILL and last >= 120

    with pytest.raises(RecordingError, match="truncated"):
        read_recording(path)
    salvaged = read_recording(path, recover=True)
    assert salvaged.salvage is not None and "no summary record" in salvaged.salvage
    periods = [m.sequence for m in salvaged.messages["/joints/measured"]]
    assert periods == list(range(len(periods)))
    assert periods[-1] >= last - _CHUNK_PERIODS - 10, (periods[-1], last)
    assert [m.message.position[0] for m in salvaged.messages["/joints/measured"]] == [float(p) for p in periods]
    assert salvaged.run["bench"] == "sigkill" and salvaged.text("bench.toml") == "x = 1\n"

    fixed = tmp_path / "fixed.mcap"
    done = subprocess.run([*HIL, "recover", str(path), "-o", str(fixed)], capture_output=True, text=True,
                          timeout=60, env=_env(), cwd=REPO)
    assert done.returncode == 0, done.stderr
    whole = read_recording(fixed)
    assert whole.salvage is None
    assert whole.counts == salvaged.counts
    assert whole.run == salvaged.run and whole.attachments == salvaged.attachments
    assert whole.metadata["recovery"]["source"] == str(path)
    assert [m.message.position for m in whole.messages["/joints/measured"]] == [
        m.message.position for m in salvaged.messages["/joints/measured"]]
    if RERUN.exists():
        check = subprocess.run([str(RERUN), "mcap", "check", str(fixed)], capture_output=True, text=True, timeout=60)
        assert check.returncode == 0, check.stderr

    # The killed file itself replays in Rerun through the salvage, and the .rrd verifies.
    rrd = tmp_path / "killed.rrd"
    replayed = _hil("replay", str(path), "--recover", "--save", str(rrd))
    assert replayed.returncode == 0, replayed.stderr
    assert "salvaged truncated" in replayed.stdout
    if RERUN.exists():
        verify = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                                timeout=60, env=_env())
        assert verify.returncode == 0, verify.stderr


def test_a_full_queue_drops_and_counts_every_lost_message(tmp_path: Path) -> None:
    path = tmp_path / "overflow.mcap"
    rec = Recorder(path, run_info={"bench": "overflow"}, queue_size=8)
    resume = rec._pause_writer()  # the writer is parked with the queue empty
    for p in range(20):
        rec.joint_state("measured", p, p / RATE, ["j1"], [float(p)])
    for p in range(5):
        rec.internals("image_error", p, p / RATE, ["e_u", "e_v", "norm"], [1.0, 2.0, 3.0])
    assert rec.lost == {"/joints/measured": 12, "/controller/image_error": 5}
    resume.set()
    summary = rec.close()
    assert summary["lost_total"] == "17"
    assert summary["lost./joints/measured"] == "12" and summary["lost./controller/image_error"] == "5"

    recording = read_recording(path)
    assert recording.counts["/joints/measured"] == 8 and "/controller/image_error" not in recording.counts
    assert recording.summary == summary
    warning = recording.messages[EVENTS_TOPIC][-1].message
    assert warning.level == 3 and warning.name == "recorder"  # WARNING
    assert "lost 17 messages" in warning.message and "/joints/measured 12" in warning.message


def test_a_caller_with_no_deadline_waits_for_room_and_loses_nothing(tmp_path: Path) -> None:
    """A lockstep run's recorder (full_wait_s): a writer that falls behind holds the control thread back."""
    path = tmp_path / "waits.mcap"
    rec = Recorder(path, run_info={"bench": "waits"}, queue_size=8, full_wait_s=30.0)
    resume = rec._pause_writer()  # the writer is parked with the queue empty: it falls behind
    done = threading.Event()

    def control() -> None:
        for p in range(20):
            rec.joint_state("measured", p, p / RATE, ["j1"], [float(p)])
        done.set()

    producer = threading.Thread(target=control, daemon=True)
    producer.start()
    assert not done.wait(0.3)  # held back at the ninth message, not dropping it
    assert rec.lost == {}
    resume.set()
    assert done.wait(10.0)
    producer.join()
    summary = rec.close()
    assert summary["lost_total"] == "0" and rec.lost == {}
    recording = read_recording(path)
    assert [m.message.position[0] for m in recording.messages["/joints/measured"]] == [float(p) for p in range(20)]


def test_a_wait_for_room_ends_and_counts_the_message_lost(tmp_path: Path) -> None:
    """The wait is bounded: a writer that never drains (here parked for good) costs lost messages, not a hang."""
    rec = Recorder(tmp_path / "bounded.mcap", run_info={"bench": "bounded"}, queue_size=4, full_wait_s=0.05)
    resume = rec._pause_writer()
    start = time.monotonic()
    for p in range(6):
        rec.joint_state("measured", p, p / RATE, ["j1"], [float(p)])
    assert rec.lost == {"/joints/measured": 2}
    assert 0.1 <= time.monotonic() - start < 5.0  # two waits of 0.05 s each
    resume.set()
    assert rec.close()["lost_total"] == "2"
    with pytest.raises(ValueError, match="full_wait_s -1 must be at least 0 s"):
        Recorder(tmp_path / "bad.mcap", run_info={}, full_wait_s=-1)


def test_recorder_contract_errors_and_png(tmp_path: Path) -> None:
    path = tmp_path / "png.mcap"
    with pytest.raises(ValueError, match="clock"):
        Recorder(path, run_info={"clock": "wall"})
    rec = Recorder(path, run_info={}, image_format="png")
    rec.internals("orientation", 0, 0.0, ["theta_c", "theta_s", "e_theta"], [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="differ"):
        rec.internals("orientation", 1, 0.02, ["theta_c", "theta_s"], [0.1, 0.2])
    with pytest.raises(ValueError, match="2 values for 3 names"):
        rec.joint_state("measured", 0, 0.0, ["a", "b", "c"], [0.0, 1.0])
    with pytest.raises(ValueError, match="level"):
        rec.log(0, 0.0, "LOUD", "task", "x")
    with pytest.raises(ValueError, match="time"):
        rec.log(0, -1.0, "INFO", "task", "x")
    image = _frame(0, 0)
    rec.image("overhead", 0, 0.0, image)
    rec.close()
    assert rec.close() == rec.close()  # idempotent
    with pytest.raises(RecordingError, match="closed"):
        rec.log(1, 0.02, "INFO", "task", "late")
    message = read_recording(path).messages[CAMERAS["overhead"]][0].message
    assert message.format == "png"
    assert np.array_equal(cv2.imdecode(np.frombuffer(message.data, np.uint8), cv2.IMREAD_COLOR), image)


def test_files_that_are_not_recordings_give_one_clear_error(tmp_path: Path) -> None:
    text = tmp_path / "RUN.mcap"
    text.write_text("hello, not mcap\n")
    with pytest.raises(RecordingError, match=r"RUN\.mcap: not an MCAP file$"):
        read_recording(text)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty\.mcap: empty file"):
        read_recording(empty, recover=True)
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "missing.mcap")


def test_any_truncation_or_damage_is_salvaged_without_crashing(session: Session, tmp_path: Path) -> None:
    data = session.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    previous = -1
    for size in [8, 9, 30, 200, 2000, *range(20_000, len(data), len(data) // 7), len(data) - 10]:
        cut.write_bytes(data[:size])
        recording = read_recording(cut, recover=True, topics=())
        assert recording.salvage is not None
        assert recording.message_count >= previous  # a longer prefix never salvages less
        previous = recording.message_count
    from mcap.reader import make_reader

    with open(session.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[2]  # damage the inside of the third chunk
    damaged = bytearray(data)
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    damaged[middle: middle + 64] = b"\xff" * 64
    cut.write_bytes(bytes(damaged))
    recording = read_recording(cut, recover=True, topics=())
    assert recording.salvage is not None and "damaged chunk" in recording.salvage
    assert 0 < recording.message_count < read_recording(session.path, topics=()).message_count
    assert max(recording.counts.values()) == PERIODS - RATE  # the other chunks are all there
    report = recover_recording(cut, tmp_path / "fixed.mcap")
    assert report.messages == recording.message_count
    assert read_recording(tmp_path / "fixed.mcap", topics=()).salvage is None


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=60, env=_env(), cwd=REPO)


def test_inspect_and_recover_cli(session: Session, tmp_path: Path) -> None:
    done = _hil("inspect", str(session.path), "--json")
    assert done.returncode == 0, done.stderr
    facts: dict[str, Any] = json.loads(done.stdout)
    counts = {c["topic"]: c["count"] for c in facts["channels"]}
    assert counts["/joints/measured"] == PERIODS and counts[CAMERAS["overhead"]] == 150
    assert facts["salvage"] is None and facts["summary"]["result"] == "success"
    assert facts["run"]["scenario"] == "pick_cube" and facts["duration_s"] == pytest.approx(4.98)

    text = _hil("inspect", str(session.path))
    assert text.returncode == 0 and "/camera/gripper/image" in text.stdout and "29.92 Hz" in text.stdout

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(session.path.read_bytes()[:300_000])
    truncated = _hil("inspect", str(cut))
    assert truncated.returncode == 0 and "salvage: recovered" in truncated.stdout
    assert _hil("recover", str(cut), "-o", str(tmp_path / "fixed.mcap")).returncode == 0
    assert read_recording(tmp_path / "fixed.mcap", topics=()).salvage is None

    not_mcap = tmp_path / "notes.txt"
    not_mcap.write_text("plain text")
    for args in (("inspect", str(tmp_path / "missing.mcap")), ("inspect", str(not_mcap)),
                 ("recover", str(not_mcap), "-o", str(tmp_path / "x.mcap"))):
        failed = _hil(*args)
        assert failed.returncode == 2 and failed.stdout == ""
        assert len(failed.stderr.strip().splitlines()) == 1, failed.stderr


def test_a_bad_period_time_or_image_is_refused_on_the_callers_thread(tmp_path: Path) -> None:
    """Checked at the call: out of MCAP's uint32 sequence, a bad value once corrupted a whole chunk."""
    path = tmp_path / "bad.mcap"
    rec = Recorder(path, run_info={})
    rec.joint_state("measured", 0, 0.0, ["a"], [0.0])
    for period in (2**32, -1, 1.5):
        with pytest.raises(ValueError, match="period"):
            rec.joint_state("measured", period, 0.01, ["a"], [1.0])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="time"):
        rec.internals("task_state", 1, 1e12, ["state_index"], [1.0])  # 1e21 ns > uint64
    with pytest.raises(ValueError, match="non-empty"):
        rec.image("overhead", 1, 0.01, np.zeros((0, 64, 3), np.uint8))
    rec.log(1, 0.02, "INFO", "task", "after the refusals")
    summary = rec.close()
    assert summary["lost_total"] == "0" and "errors" not in summary
    recording = read_recording(path)
    assert recording.salvage is None and recording.undecodable == 0
    assert recording.counts == {"/joints/measured": 1, EVENTS_TOPIC: 1}


def test_a_stalled_loop_still_puts_the_open_chunk_on_disk(tmp_path: Path) -> None:
    """No new message for chunk_seconds of wall time: the open chunk is flushed (what a kill would lose)."""
    import time

    path = tmp_path / "stalled.mcap"
    rec = Recorder(path, run_info={}, chunk_seconds=0.2)
    for p in range(5):
        rec.joint_state("measured", p, p * 0.01, ["a"], [float(p)])
    deadline = time.monotonic() + 5.0
    count = 0
    while time.monotonic() < deadline and count < 5:
        time.sleep(0.1)
        count = read_recording(path, recover=True).counts.get("/joints/measured", 0)
    assert count == 5
    rec.close()
    assert read_recording(path).counts["/joints/measured"] == 5


def test_a_recorder_left_open_is_finished_at_interpreter_exit(tmp_path: Path) -> None:
    path = tmp_path / "left_open.mcap"
    child = textwrap.dedent("""
        import sys
        from recordings import Recorder
        rec = Recorder(sys.argv[1], run_info={"bench": "exit"})
        for p in range(30):
            rec.joint_state("measured", p, p * 0.01, ["j1"], [float(p)])
        raise SystemExit(3)  # no close()
    """)
    done = subprocess.run([sys.executable, "-c", child, str(path)], capture_output=True, text=True, timeout=60,
                          env=_env(), cwd=REPO)
    assert done.returncode == 3, done.stderr
    recording = read_recording(path)  # complete, no recover needed
    assert recording.counts == {"/joints/measured": 30}
    assert recording.summary is not None and recording.summary["aborted"] == "interpreter exit"


def test_a_fault_in_flight_is_not_replaced_by_a_failing_recording(tmp_path: Path) -> None:
    def disk_full() -> None:
        raise OSError(28, "No space left on device")

    with pytest.raises(RuntimeError, match="following error") as caught, \
            Recorder(tmp_path / "fault.mcap", run_info={}) as rec:
        rec.joint_state("measured", 0, 0.0, ["a"], [0.0])
        rec._writer.finish = disk_full  # type: ignore[method-assign]
        raise RuntimeError("pulse_card: following error on joint 2")
    notes = getattr(caught.value, "__notes__", [])
    assert len(notes) == 1 and "recording failed" in notes[0] and "No space left on device" in notes[0]

    rec = Recorder(tmp_path / "plain.mcap", run_info={})
    rec._writer.finish = disk_full  # type: ignore[method-assign]
    with pytest.raises(RecordingError, match=r"finishing failed: No space left on device$"):
        rec.close()
    with pytest.raises(RecordingError, match="finishing failed"):
        rec.close()  # a second close says the same, it does not pretend success


def test_an_unexpected_error_in_the_writer_thread_is_reported_by_close(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "bug.mcap", run_info={})
    rec.joint_state("measured", 0, 0.0, ["a"], [0.0])

    def broken(name: str, data: dict[str, str]) -> None:
        raise TypeError("metadata values must be str")

    rec._writer.add_metadata = broken  # type: ignore[method-assign]
    with pytest.raises(RecordingError, match="finishing failed: TypeError: metadata values must be str"):
        rec.close()


def test_salvage_memory_stays_within_the_file_on_a_huge_inner_length(session: Session, tmp_path: Path) -> None:
    """A damaged chunk claiming 1 GiB of data must not make the reader allocate 1 GiB."""
    import struct
    import tracemalloc

    from mcap.reader import make_reader

    data = bytearray(session.path.read_bytes())
    with open(session.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[1]
    at = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4  # opcode, length, start, end, size, crc
    compression_length = struct.unpack_from("<I", data, at)[0]
    struct.pack_into("<Q", data, at + 4 + compression_length, 2**30)  # the chunk's data length
    cut = tmp_path / "huge.mcap"
    cut.write_bytes(bytes(data[: summary.chunk_indexes[3].chunk_start_offset]))
    tracemalloc.start()
    try:
        recording = read_recording(cut, recover=True, topics=())
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert recording.salvage is not None and recording.message_count > 0
    assert peak < 4 * len(data) + 64 * 2**20, peak
