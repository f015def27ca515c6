"""`hil calibrate reference-pixel` on the twin against known truth (in process and through `hil emulate bench`'s
real transports), and `hil run` on the calibrated bench file placing objects on the twin."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from control.controllers import controller_class
from control.kinematics import ToolPose, forward
from hil.calibration.reference_pixel import TWIN_OBJECT
from hil.cli import main
from hil.run.assembly import run_bench
from hil.run.cameras import DEFAULT_OBJECT_TOP, gripper_mount, pinhole_model
from hil.run.config import load_bench, load_scenario
from sim_backends.workcell import SceneObject, WorkCell
from sim_backends.workcell.render import project_centroids
from tests.calibration_benches import bench_pair


def true_reference_pixel(twin: Path, controller: str = "hardware_aware") -> tuple[float, float]:
    """Where the twin's camera sees a sphere centred under the jaws at Z_move: its silhouette's centroid through
    the twin's mount and intrinsics, the tool at the ready pose's x, y, yaw."""
    truth = load_bench(twin)
    z_move = controller_class(controller).travel_height
    ready = truth.arm.ready
    ik = truth.arm.solve(ToolPose(ready.x, ready.y, z_move, ready.yaw), np.zeros(5))
    assert ik.ok and ik.q is not None
    camera_pose = gripper_mount(truth, z_move, DEFAULT_OBJECT_TOP).camera_pose(forward(truth.arm.dh, ik.q))
    sphere = SceneObject(TWIN_OBJECT.name, "sphere", "red", (ready.x, ready.y, 0.0), TWIN_OBJECT.size)
    u, v = project_centroids(WorkCell(objects=(sphere,)), camera_pose, pinhole_model(truth.gripper))[sphere.name]
    return u, v


def _written_pixel(path: Path) -> tuple[float, float]:
    u, v = tomllib.loads(path.read_text())["bench"]["cameras"]["gripper"]["reference_pixel"]
    return float(u), float(v)


def test_reference_pixel_on_the_twin_within_1_px(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench, twin = bench_pair(tmp_path)
    out = tmp_path / "calibrated.toml"
    assert main(["calibrate", "reference-pixel", "--bench", str(bench), "--twin", str(twin), "--out", str(out),
                 "--recording", str(tmp_path / "ref.mcap")]) == 0
    printed = capsys.readouterr().out
    truth = true_reference_pixel(twin)
    found = _written_pixel(out)
    assert np.hypot(found[0] - truth[0], found[1] - truth[1]) < 1.0, (found, truth)
    assert np.hypot(found[0] - 320.0, found[1] - 320.0) > 10.0  # the bench file's old value was far off
    assert re.search(r"twin truth: \[[\d.]+, [\d.]+\] px, error 0\.\d\d px", printed), printed
    assert load_bench(out).reference_pixel == pytest.approx(found)


def test_hil_run_on_the_calibrated_bench_places_objects_on_the_twin(tmp_path: Path) -> None:
    """Hand-eye, then reference pixel, then a two-object run against the truth twin: both placed, as the world
    judges; the uncalibrated bench file places fewer on the same twin (the calibration is what made it work)."""
    bench, twin = bench_pair(tmp_path)
    eye, ref = tmp_path / "hand_eye.toml", tmp_path / "calibrated.toml"
    assert main(["calibrate", "hand-eye", "--bench", str(bench), "--twin", str(twin), "--out", str(eye),
                 "--views", "8", "--speed", "1.0", "--recording", str(tmp_path / "eye.mcap")]) == 0
    assert main(["calibrate", "reference-pixel", "--bench", str(eye), "--twin", str(twin), "--out", str(ref),
                 "--speed", "1.0", "--recording", str(tmp_path / "ref.mcap")]) == 0
    scenario = tmp_path / "scenario.toml"
    scenario.write_text('[scenario]\nworkcell = "default"\nseed = 0\ntasks = ["red_sphere", "green_cube"]\n')
    summary = tmp_path / "run.json"
    assert main(["run", str(scenario), "--bench", str(ref), "--twin", str(twin), "--out", str(tmp_path / "run.mcap"),
                 "--summary", str(summary)]) == 0
    calibrated = json.loads(summary.read_text())
    assert calibrated["objects_placed"] == 2 and not calibrated["faults"]
    assert [p["correct"] and p["judged_by"] == "world" for p in calibrated["placements"]] == [True, True]
    nominal = run_bench(load_bench(bench), load_scenario(scenario), tmp_path / "nominal.mcap", twin=load_bench(twin))
    assert nominal.objects_placed < 2


def test_reference_pixel_through_the_twins_real_transports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hil emulate bench --calibration reference-pixel` in its own process (the card on a pty, MJPEG cameras,
    the world on the wall clock, a sphere under the ready pose), built from the truth; the physical bench
    file it writes is calibrated through those transports."""
    _bench, twin_file = bench_pair(tmp_path)
    physical = tmp_path / "physical.toml"
    twin = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "bench", "--bench", str(twin_file),
                             "--calibration", "reference-pixel", "--write-bench", str(physical)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert twin.stdout is not None
        lines = [twin.stdout.readline() for _ in range(5)]
        assert lines[3] == f"bench file: {physical}\n" and lines[4].startswith("emulated bench: 1 objects"), lines
        out = tmp_path / "calibrated.toml"
        code = main(["calibrate", "reference-pixel", "--bench", str(physical), "--yes", "--speed", "1.0",
                     "--out", str(out), "--recording", str(tmp_path / "ref.mcap")])
        twin.send_signal(signal.SIGINT)
        twin.communicate(timeout=20)
    finally:
        if twin.poll() is None:
            twin.kill()
    assert code == 0, capsys.readouterr().err
    found, truth = _written_pixel(out), true_reference_pixel(twin_file)
    assert np.hypot(found[0] - truth[0], found[1] - truth[1]) < 1.0, (found, truth)
    assert "twin truth" not in capsys.readouterr().out  # a physical bench knows no truth
    assert load_bench(out).kind == "physical"
