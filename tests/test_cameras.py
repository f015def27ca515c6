"""Cameras behind one interface: OpenCV VideoCapture over a real video file, and the synthetic camera."""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.cameras import Camera, CameraError, Frame, VideoCaptureCamera
from hil.emulated.synthetic_camera import SyntheticCamera
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import overhead_camera_pose, render


def _write_video(path: Path, count: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (160, 120))
    assert writer.isOpened()
    for i in range(count):
        image = np.full((120, 160, 3), 40, np.uint8)
        cv2.rectangle(image, (10 + 10 * i, 30), (40 + 10 * i, 60), (0, 0, 255), -1)
        writer.write(image)
    writer.release()


def test_video_file_frames_are_indexed_stamped_and_end_with_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    _write_video(path, 5)
    ticks = itertools.count(100.0, 0.5)
    with VideoCaptureCamera(str(path), clock=lambda: next(ticks)) as camera:
        assert isinstance(camera, Camera)
        frames = [camera.read() for _ in range(5)]
        with pytest.raises(CameraError, match=r"camera .*clip\.avi: read failed \(end of stream"):
            camera.read()
    assert [f.index for f in frames] == list(range(5))
    assert [f.stamp for f in frames] == [100.0, 100.5, 101.0, 101.5, 102.0]
    assert all(f.image.shape == (120, 160, 3) and f.source == str(path) for f in frames)
    red = frames[2].image[45, 35]
    assert red[2] > 200 and red[0] < 60
    with pytest.raises(CameraError, match="read after release"):
        camera.read()


def test_default_clock_is_monotonic(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    _write_video(path, 3)
    camera = VideoCaptureCamera(str(path))
    stamps = [camera.read().stamp for _ in range(3)]
    camera.release()
    camera.release()
    assert stamps == sorted(stamps)


def test_absent_device_and_file_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match=r"^camera 97: cannot open \(no such device\)$"):
        VideoCaptureCamera(97)
    with pytest.raises(CameraError, match=r"missing\.avi: cannot open \(no such file\)"):
        VideoCaptureCamera(str(tmp_path / "missing.avi"))
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video")
    with pytest.raises(CameraError, match="cannot open"):
        VideoCaptureCamera(str(junk))


def test_synthetic_camera_renders_the_cell_on_the_bench_clock() -> None:
    cell, pose = default_workcell(), overhead_camera_pose()
    t = [0.0]
    camera = SyntheticCamera.of_workcell(lambda: cell, lambda: pose, clock=lambda: t[0], source="overhead")
    assert isinstance(camera, Camera)
    first = camera.read()
    t[0] = 0.02
    second = camera.read()
    assert isinstance(first, Frame) and (first.index, second.index) == (0, 1)
    assert (first.stamp, second.stamp) == (0.0, 0.02) and first.source == "overhead"
    assert np.array_equal(first.image, render(cell, pose))
