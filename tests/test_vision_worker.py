"""Vision off the control thread (hil/run/vision_worker.py) and the frame reuse of the emulated cameras.

The camera is a real rendered one (the default work cell from the overhead pose); the detector
stands in for the shape detector where the test is about the worker's threading, not about vision:
it records which thread ran it and finds the image's brightest pixel.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from control.vision.pipeline import Detection
from drivers.cameras import CameraError, Frame
from hil.emulated.camera_faults import FaultyCamera
from hil.emulated.synthetic_camera import SyntheticCamera
from hil.run.vision_worker import VisionWorker
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import overhead_camera_pose


class _Brightest:
    """A detector of the brightest pixel, recording the threads it ran on and its resets."""

    def __init__(self) -> None:
        self.threads: set[int] = set()
        self.resets = 0

    def detect(self, image: np.ndarray, colour: str, label: str) -> list[Detection]:
        self.threads.add(threading.get_ident())
        v, u = np.unravel_index(int(image.sum(axis=2).argmax()), image.shape[:2])
        return [Detection(label, colour, (float(u), float(v)), np.zeros((0, 1, 2), np.int32), 1.0)]

    def reset(self) -> None:
        self.resets += 1


def _camera(moving: list[float]) -> SyntheticCamera:
    """The default cell seen from above, from a pose that drifts by `moving[0]` m per frame in x."""
    cell, start = default_workcell(), overhead_camera_pose()
    frames = [0]

    def pose() -> np.ndarray:
        frames[0] += 1
        p = start.copy()
        p[0, 3] += moving[0] * frames[0]
        return p

    return SyntheticCamera.of_workcell(lambda: cell, pose, time.monotonic, seed=3, source="overhead")


def _wait(cond, timeout: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_the_worker_detects_off_the_calling_thread_and_hands_the_newest_measurement() -> None:
    detector = _Brightest()
    worker = VisionWorker(_camera([0.001]), detector).start()
    try:
        assert worker.latest() is None  # nothing wanted yet: nothing measured
        worker.want(("red", "sphere"))
        _wait(lambda: worker.latest() is not None and worker.latest().seq >= 3)  # type: ignore[union-attr]
        first = worker.latest()
        assert first is not None and first.target == ("red", "sphere") and first.detections[0].label == "sphere"
        _wait(lambda: worker.latest().seq > first.seq)  # type: ignore[union-attr]
        newer = worker.latest()
        assert newer is not None and newer.frame.index > first.frame.index and newer.frame.stamp >= first.frame.stamp
        assert detector.threads and threading.get_ident() not in detector.threads
        assert detector.resets == 1  # the first target starts with a fresh track
    finally:
        worker.close()


def test_a_new_target_drops_the_old_measurement_and_resets_the_track() -> None:
    detector = _Brightest()
    worker = VisionWorker(_camera([0.001]), detector).start()
    try:
        worker.want(("red", "sphere"))
        _wait(lambda: worker.latest() is not None)
        worker.want(("green", "cube"))
        got = worker.latest()
        assert got is None or got.target == ("green", "cube")  # never the old object's
        _wait(lambda: worker.latest() is not None)
        assert worker.latest().target == ("green", "cube") and detector.resets == 2  # type: ignore[union-attr]
        worker.want(None)
        assert worker.latest() is None
        time.sleep(0.05)
        idle = worker.detections_run
        time.sleep(0.1)
        assert worker.detections_run <= idle + 1  # idle: at most the detection that was running
    finally:
        worker.close()


def test_a_camera_lost_in_the_worker_is_raised_to_the_loop() -> None:
    clock = [0.0]
    camera = FaultyCamera(_camera([0.0]), "gripper", lambda: clock[0])
    worker = VisionWorker(camera, _Brightest()).start()
    try:
        worker.want(("red", "sphere"))
        _wait(lambda: worker.latest() is not None)
        camera.start("camera_lost", 0.0)

        def raised() -> bool:
            try:
                worker.latest()
            except CameraError:
                return True
            return False

        _wait(raised)
        with pytest.raises(CameraError, match="camera is gone"):
            worker.latest()
    finally:
        worker.close()


def test_an_unchanged_scene_is_the_same_frame_again_with_a_fresh_stamp() -> None:
    cell, pose = default_workcell(), overhead_camera_pose()
    stamp = [0.0]
    key = [b"a"]
    camera = SyntheticCamera.of_workcell(lambda: cell, lambda: pose, lambda: stamp[0], seed=1,
                                         scene_key=lambda: key[0])
    first = camera.read()
    stamp[0] = 0.02
    again = camera.read()
    assert again.image is first.image and (again.stamp, again.index) == (0.02, 1) and camera.rendered == 1
    with pytest.raises(ValueError, match="read-only"):
        again.image[0, 0] = 0  # handed out twice: nobody may draw on it
    key[0] = b"b"
    moved = camera.read()
    assert moved.image is not first.image and camera.rendered == 2
    assert isinstance(moved, Frame) and moved.image.shape == first.image.shape
    # without a key every read renders, as before
    plain = SyntheticCamera.of_workcell(lambda: cell, lambda: pose, lambda: 0.0, seed=1)
    a, b = plain.read(), plain.read()
    assert plain.rendered == 2 and a.image is not b.image


def test_the_emulated_gripper_camera_renders_again_when_an_object_or_the_pose_moves() -> None:
    import contextlib

    from hil.emulated.plant import EmulatedPlant
    from hil.run.config import load_bench

    bench = load_bench()
    with contextlib.ExitStack() as stack:
        plant = EmulatedPlant(bench, default_workcell(), stack, seed=0, now=lambda: 0.0)
        pose = overhead_camera_pose(0.4)
        plant.set_gripper_camera_pose(lambda: pose)
        camera = plant.faulty["gripper"].camera
        plant.gripper.read()
        plant.gripper.read()
        assert camera.rendered == 1
        plant.world.objects[0].position = plant.world.objects[0].position + np.array([0.01, 0.0, 0.0])
        plant.gripper.read()
        assert camera.rendered == 2
        pose = overhead_camera_pose(0.41)
        plant.gripper.read()
        plant.overhead.read()
        plant.overhead.read()
        assert camera.rendered == 3 and plant.faulty["overhead"].camera.rendered == 1


class _Holding:
    """What `BenchLoop.hold_while` uses of the loop: its clock, the command it holds, `act`."""

    def __init__(self, clock: object) -> None:
        self.clock, self.q_cmd, self.held = clock, np.array([0.1, 0.2]), []

    def act(self, q: np.ndarray) -> None:
        self.held.append(q.copy())
        self.clock.tick()  # type: ignore[attr-defined]


def test_hold_while_keeps_the_wall_clock_loop_commanding_and_lockstep_runs_between_periods() -> None:
    from hil.run.clocks import LockstepClock, RealtimeClock
    from hil.run.loop import BenchLoop

    realtime = _Holding(RealtimeClock(0.01))
    realtime.clock.start()  # type: ignore[attr-defined]
    assert BenchLoop.hold_while(realtime, lambda: time.sleep(0.1) or "plan") == "plan"  # type: ignore[arg-type]
    assert len(realtime.held) >= 5 and all(np.array_equal(q, [0.1, 0.2]) for q in realtime.held)
    with pytest.raises(ValueError, match="no markers"):
        BenchLoop.hold_while(realtime, lambda: (_ for _ in ()).throw(ValueError("no markers")))  # type: ignore[arg-type]
    lockstep = _Holding(LockstepClock(0.02))
    assert BenchLoop.hold_while(lockstep, lambda: 7) == 7 and lockstep.held == []  # type: ignore[arg-type]
