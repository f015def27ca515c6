"""The emulated cameras rendered in a child process (hil/emulated/render_process.py): the same frames as in
process, every failure a clear camera error, and a real-time emulated plant rendering there."""

from __future__ import annotations

import contextlib
import os
import signal
import time

import numpy as np
import pytest

from drivers.cameras import CameraError
from hil.emulated.render_process import CameraSpec, RenderProcess
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import default_workcell
from sim_backends.workcell.render import RenderCache, RenderParams, overhead_camera_pose, render

CAMERA = PinholeCamera(width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0)


def _poses() -> list[np.ndarray]:
    """An overhead view, then the camera lower and shifted: three different frames."""
    poses = []
    for dx, height in ((0.0, 1.2), (0.05, 0.9), (0.05, 0.9), (-0.04, 0.7)):
        pose = overhead_camera_pose(height, (0.25, 0.0))
        pose[0, 3] += dx
        poses.append(pose)
    return poses


@pytest.fixture
def process() -> RenderProcess:
    with RenderProcess({"gripper": CameraSpec(CAMERA, RenderParams(noise_sigma=2.0, blur_ksize=3), seed=7),
                        "overhead": CameraSpec(CAMERA, seed=3)}) as proc:
        yield proc


def test_the_child_renders_the_same_bits_as_rendering_in_process_noise_included(process: RenderProcess) -> None:
    cell = default_workcell()
    spec = process.specs["gripper"]
    rng, cache = np.random.default_rng(spec.seed), RenderCache()
    assert process.pid is not None and process.pid != os.getpid()
    for pose in _poses():
        expected = render(cell, pose, CAMERA, params=spec.params, rng=rng, cache=cache)
        image = process.render("gripper", cell, pose)
        assert image.shape == (240, 320, 3) and image.dtype == np.uint8
        assert np.array_equal(image, expected)
        image[0, 0] = 0  # the caller owns a writable copy
    assert process.frames == {"gripper": 4, "overhead": 0}


def test_a_failed_render_is_the_cameras_error_and_the_child_goes_on(process: RenderProcess) -> None:
    cell = default_workcell()
    with pytest.raises(CameraError, match=r"camera gripper: render failed in the render process: ") as err:
        process.render("gripper", cell, np.eye(3))  # not a 4x4 pose
    assert err.value.name is None and err.value.source == "gripper"
    assert process.render("gripper", cell, _poses()[0]).shape == (240, 320, 3)


def test_a_child_that_dies_is_a_camera_error_at_once_not_a_hang(process: RenderProcess) -> None:
    assert process.pid is not None
    os.kill(process.pid, signal.SIGKILL)
    time.sleep(0.1)
    start = time.monotonic()
    with pytest.raises(CameraError, match=r"camera overhead: render process exited \(code -9\)"):
        process.render("overhead", default_workcell(), _poses()[0])
    assert time.monotonic() - start < 1.0


def test_a_child_that_stops_answering_fails_the_camera_after_the_timeout(process: RenderProcess,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import hil.emulated.render_process as module

    monkeypatch.setattr(module, "ANSWER_TIMEOUT_S", 0.2)
    assert process.pid is not None
    os.kill(process.pid, signal.SIGSTOP)
    try:
        with pytest.raises(CameraError, match=r"camera gripper: render process did not answer within 0.2 s"):
            process.render("gripper", default_workcell(), _poses()[0])
    finally:
        os.kill(process.pid, signal.SIGCONT)


def test_close_ends_the_child_and_later_frames_are_refused() -> None:
    proc = RenderProcess({"gripper": CameraSpec(CAMERA)}).start()
    pid = proc.pid
    proc.close()
    assert pid is not None and proc._process is not None and proc._process.poll() is not None
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, 0)
        pytest.fail("the render process is still running")
    with pytest.raises(CameraError, match="camera gripper: render process closed"):
        proc.render("gripper", default_workcell(), _poses()[0])


def test_a_realtime_emulated_plant_renders_its_cameras_in_the_child() -> None:
    from hil.emulated.plant import EmulatedPlant
    from hil.run.config import load_bench, load_scenario
    from hil.run.tasks import make_workcell

    bench = load_bench()
    with contextlib.ExitStack() as stack:
        plant = EmulatedPlant(bench, make_workcell(load_scenario(), 0), stack)
        plant.connect(realtime=True)
        assert plant.render_process is not None and plant.render_process.pid != os.getpid()
        frame = plant.gripper.read()
        assert frame.image.shape == (bench.gripper.height, bench.gripper.width, 3)
        assert plant.render_process.frames["gripper"] >= 1 and plant.render_process.frames["overhead"] >= 1
    assert plant.render_process._process is not None and plant.render_process._process.poll() is not None
