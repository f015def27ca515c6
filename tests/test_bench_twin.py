"""The emulated twin of a physical bench: MJPEG cameras over HTTP, the card on a pty, and `hil run`
taking the physical code path against them end to end."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drivers.cameras import CameraError, LatestFrameCamera, VideoCaptureCamera
from hil.cli import main
from hil.run.config import load_bench
from hil.run.config_files import builtin_config, set_toml_values
from recordings import read_recording
from sim_backends.mjpeg_camera import MjpegCameraServer


def _numbered(counter: list[int]) -> np.ndarray:
    """A frame whose grey level is its number (mod 250), so a client can tell frames apart."""
    counter[0] += 1
    return np.full((120, 160, 3), counter[0] % 250, np.uint8)


def test_mjpeg_camera_is_read_by_opencv_like_an_ip_camera() -> None:
    counter = [0]
    server = MjpegCameraServer({"cam": lambda: _numbered(counter)}, fps=60.0)
    with server, VideoCaptureCamera(server.url("cam")) as camera:
        frames = [camera.read() for _ in range(5)]
    levels = [int(f.image.mean().round()) for f in frames]
    assert all(f.image.shape == (120, 160, 3) for f in frames)
    assert levels == sorted(levels) and len(set(levels)) == 5  # new frames, in order, none repeated
    assert server.url("cam").startswith("http://127.0.0.1:") and server.url("cam").endswith("/cam.mjpg")


def test_unknown_camera_and_failing_renderer_are_clear_camera_errors() -> None:
    def broken() -> np.ndarray:
        if counter[0] >= 3:
            raise RuntimeError("lens cap on")
        return _numbered(counter)

    counter = [0]
    with MjpegCameraServer({"cam": broken}, fps=60.0) as server:
        with pytest.raises(CameraError, match=r"nope\.mjpg: cannot open"):
            VideoCaptureCamera(server.url("nope"))
        with LatestFrameCamera.open(server.url("cam")) as camera:
            deadline = time.monotonic() + 10
            with pytest.raises(CameraError, match=r"cam\.mjpg: read failed"):
                while time.monotonic() < deadline:
                    camera.read()
                    time.sleep(0.02)
        assert server.errors == {"cam": "RuntimeError: lens cap on"}


def test_set_toml_values_edits_the_right_tables_and_keeps_comments() -> None:
    text = ('[bench]\nkind = "emulated"   # the kind\n\n[bench.cameras.gripper]\nsource = ""  # URL\n'
            '[other]\nsource = 1\n')
    out = set_toml_values(text, {"bench.cameras.gripper": {"source": "http://x/g.mjpg"},
                                 "bench": {"kind": "physical", "device": "/dev/ttyUSB0", "period_s": 0.01}})
    assert out == ('[bench]\nkind = "physical"   # the kind\ndevice = "/dev/ttyUSB0"\nperiod_s = 0.01\n\n'
                   '[bench.cameras.gripper]\nsource = "http://x/g.mjpg"  # URL\n[other]\nsource = 1\n')
    assert tomllib.loads(out)["bench"]["cameras"]["gripper"]["source"] == "http://x/g.mjpg"
    assert set_toml_values(text, {"bench": {"kind": 'say "hi"'}}).startswith('[bench]\nkind = "say \\"hi\\""')
    added = set_toml_values(text, {"bench.limits": {"max_joint_step": 0.02}})  # a missing table is added
    assert tomllib.loads(added)["bench"]["limits"] == {"max_joint_step": 0.02} and "# the kind" in added
    with pytest.raises(ValueError, match=r"\[bench\.kind\]: kind is a value, not a table"):
        set_toml_values(text, {"bench.kind": {"x": 1}})


def test_a_bench_file_made_physical_keeps_its_comments_and_loads(tmp_path: Path) -> None:
    text = builtin_config("pulse_card_5dof.toml").read_text()
    out = set_toml_values(text, {"bench": {"kind": "physical", "device": "/dev/ttyUSB0", "clock": "realtime"},
                                 "bench.cameras.overhead": {"source": "http://127.0.0.1:1/overhead.mjpg"},
                                 "bench.cameras.gripper": {"source": 2}})
    comments = [line for line in text.splitlines() if "#" in line]
    assert comments and all(c.split("#", 1)[1] in out for c in comments)
    path = tmp_path / "physical.toml"
    path.write_text(out)
    bench = load_bench(path)
    assert (bench.kind, bench.device, bench.clock) == ("physical", "/dev/ttyUSB0", "realtime")
    assert (bench.overhead.source, bench.gripper.source) == ("http://127.0.0.1:1/overhead.mjpg", 2)


@pytest.mark.timeout(150)
@pytest.mark.parametrize("arm", ["pulse_card_5dof.toml", "dynamixel_5dof.toml", "can_5dof.toml"])
def test_hil_run_on_the_twin_takes_the_physical_path_and_the_world_agrees(tmp_path: Path, arm: str) -> None:
    bench_file, judged = tmp_path / "physical.toml", tmp_path / "placements.json"
    twin = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "bench", "--bench", str(builtin_config(arm)),
                             "--write-bench", str(bench_file), "--placements", str(judged)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert twin.stdout is not None
        lines = [twin.stdout.readline() for _ in range(4)]
        # a pty, or the CAN bus served over socketcand (python-can's client opens it from this process)
        assert re.fullmatch(r"device: (/dev/pts/\d+|socketcand:127\.0\.0\.1:\d+/can0)\n", lines[0]), lines
        assert re.fullmatch(r"camera overhead: http://127\.0\.0\.1:\d+/overhead\.mjpg\n", lines[1]), lines
        assert lines[3] == f"bench file: {bench_file}\n"
        scenario = tmp_path / "one.toml"
        scenario.write_text('[scenario]\nworkcell = "default"\ntasks = ["red_sphere"]\n')
        out, summary = tmp_path / "twin.mcap", tmp_path / "twin.json"
        code = main(["run", str(scenario), "--bench", str(bench_file), "--out", str(out), "--summary", str(summary)])
        result = json.loads(summary.read_text())
        assert code == 0, result
        assert result["clock"] == "realtime" and result["objects_placed"] == 1
        assert result["placements"] == [{"object": "red_sphere", "hole": "red_box_round", "correct": True,
                                          "judged_by": "controller"}]
        rec = read_recording(out)
        assert rec.metadata["run"]["bench_kind"] == "physical"
        assert len(rec.messages["/camera/gripper/image"]) > 50
        twin.send_signal(signal.SIGINT)
        stdout, stderr = twin.communicate(timeout=20)
        assert twin.returncode == 0, stderr
    finally:
        if twin.poll() is None:
            twin.kill()
    # the ground truth: the simulated world saw the sphere land in its own hole
    world = json.loads(judged.read_text())
    assert [(p["object"], p["hole"], p["correct"]) for p in world["placements"]] == [
        ("red_sphere", "red_box_round", True)]
    assert world["camera_errors"] == {}
    assert "placement: red_sphere -> red_box_round: correct" in stdout


def test_the_twin_takes_the_same_fault_plans(tmp_path: Path) -> None:
    """`hil emulate bench --faults PLAN.toml`: the plan's wire faults on the twin's link, its faults at
    periods on the twin's clock; a camera fault (the MJPEG streams have none) refused in one line."""
    from hil.emulated.twin import BenchTwin
    from hil.run.config import load_scenario
    from hil.run.config_files import BenchConfigError
    from hil.run.fault_plan import load_fault_plan

    bench = load_bench(builtin_config("pulse_card_5dof.toml"))
    plan_file = tmp_path / "plan.toml"
    plan_file.write_text('[faults]\nseed = 4\ncorrupt = 0.01\ndrop = 0.02\n'
                         '[[faults.at]]\nperiod = 5\nfault = "silent"\n')
    plan = load_fault_plan(plan_file)
    with BenchTwin(bench, load_scenario(None), faults=plan.wire(0), plan=plan, port=0) as twin:
        card = twin.emulator.emulator  # type: ignore[attr-defined]
        assert (card.faults.corrupt_rx, card.faults.drop_tx, card.faults.seed) == (0.01, 0.02, 4)
        deadline = time.monotonic() + 5.0
        while not card.faults.silent and time.monotonic() < deadline:  # period 5: 0.1 s after the start
            time.sleep(0.02)
        assert card.faults.silent and not twin.pending
    plan_file.write_text('[faults]\n[[faults.at]]\nperiod = 5\nfault = "camera_black"\ncamera = "gripper"\n')
    with pytest.raises(BenchConfigError, match=r"^hil emulate bench: fault 'camera_black': the twin's MJPEG cameras "
                       r"take no injected faults"):
        BenchTwin(bench, load_scenario(None), plan=load_fault_plan(plan_file))
