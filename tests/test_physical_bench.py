"""`hil run` on a physical bench: real camera sources (video files via OpenCV) and a card behind a real pty.

Nothing here is rendered by the bench: the overhead and gripper cameras are `cv2.VideoCapture`
sources named in the bench file, and the card is the emulator in real-time mode reached only
through its device path, exactly as a physical card on /dev/ttyUSB0 would be.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.cameras import CameraError, LatestFrameCamera
from hil.cli import main
from hil.run import run_bench
from hil.run.config import ConfigFileError, load_bench, load_scenario
from hil.run.config_files import builtin_config
from recordings import read_recording
from sim_backends.pulse_card import PulseCardEmulator
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import overhead_camera_pose, render


def _write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for image in frames:
        writer.write(image)
    writer.release()
    return path


def _bench_file(tmp_path: Path, device: str, overhead: str | int, gripper: str | int, **edits: str) -> Path:
    """The built-in bench file made physical: kind, device, real-time clock and the two camera sources."""
    text = builtin_config("pulse_card_5dof.toml").read_text()
    text = text.replace('kind = "emulated"', 'kind = "physical"').replace('device = ""', f'device = "{device}"')
    text = text.replace('clock = "lockstep"', 'clock = "realtime"')
    sources = iter([overhead, gripper])
    text = re.sub(r'^source = ""', lambda _m: f"source = {_toml(next(sources))}", text, flags=re.M)
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "physical.toml"
    path.write_text(text)
    return path


def _toml(value: str | int) -> str:
    return str(value) if isinstance(value, int) else f'"{value}"'


def _n_axes() -> int:
    bench = load_bench()
    return len(bench.driver["joints"]) + (1 if "gripper" in bench.driver else 0)


@pytest.fixture
def card() -> Iterator[PulseCardEmulator]:
    """A real-time card behind a pty: to the bench it is just a serial device."""
    with PulseCardEmulator(n_axes=_n_axes(), mode="realtime") as emulator:
        yield emulator


@pytest.fixture(scope="module")
def videos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An overhead clip of the default table (10 s) and a gripper clip (3 s), both 640x480 at 30 fps."""
    root = tmp_path_factory.mktemp("videos")
    cell = default_workcell()
    top = render(cell, overhead_camera_pose(1.0, (0.25, 0.0)), rng=np.random.default_rng(0))
    near = render(cell, overhead_camera_pose(0.35, (0.25, 0.1)), rng=np.random.default_rng(1))
    return {"overhead": _write_video(root / "overhead.avi", [top] * 300, 30.0),
            "gripper": _write_video(root / "gripper.avi", [near] * 90, 30.0),
            "small": _write_video(root / "small.avi", [cv2.resize(top, (320, 240))] * 30, 30.0)}


@pytest.mark.timeout(60)
def test_physical_bench_calibrates_from_the_real_overhead_frame_and_stops_when_a_camera_ends(
        tmp_path: Path, card: PulseCardEmulator, videos: dict[str, Path]) -> None:
    bench = load_bench(_bench_file(tmp_path, card.device_path, str(videos["overhead"]), str(videos["gripper"])))
    assert not bench.emulated and bench.clock == "realtime"
    result = run_bench(bench, load_scenario(), tmp_path / "phys.mcap", seed=0)

    # the gripper clip ends after 3 s: a camera fault, named, with a controlled stop of the real card
    assert [(f.device, "end of stream" in f.cause) for f in result.faults] == [("camera/gripper", True)]
    assert result.clock == "realtime" and result.summary()["success"] is False
    rec = read_recording(tmp_path / "phys.mcap")
    events = [e.message.message for e in rec.messages["/events"]]
    assert any(f"physical bench on {card.device_path}" in e for e in events)
    assert any(re.match(r"overhead camera: 4 markers, rms \d\.\d\d px", e) for e in events), events
    assert any("camera" in e and "end of stream" in e and "controlled stop" in e for e in events), events
    assert rec.messages["/camera/gripper/image"] and rec.messages["/camera/overhead/image"]
    # the arm really moved, through the card: the measured joints left the start pose
    measured = np.array([m.message.position for m in rec.messages["/joints/measured"]])
    assert np.abs(measured[-1] - measured[0]).max() > 0.1
    with card.lock:
        assert all(axis.rate == 0 for axis in card.card.axes) and not card.card.queue  # at rest
    # the first task was planned from the real frame: the red sphere within 5 mm of where it lies
    truth = next(o for o in default_workcell().objects if o.name == "red_sphere").position[:2]
    start = next(e for e in events if e.startswith("red_sphere: start"))
    xy = np.array([float(v) for v in re.search(r"at \(([-\d.]+), ([-\d.]+)\) m", start).groups()])  # type: ignore[union-attr]
    assert np.hypot(*(xy - truth)) < 0.005, (start, truth)


def test_camera_that_cannot_be_opened_is_one_line_and_exit_2(tmp_path: Path, card: PulseCardEmulator,
                                                             videos: dict[str, Path],
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        "missing": (str(tmp_path / "none.avi"), r"bench\.cameras\.overhead\.source: camera .*none\.avi: cannot open"),
        "size": (str(videos["small"]), r"bench\.cameras\.overhead\.source: camera .*small\.avi delivers 320x240 "
                                       r"frames, the bench file says 640x480"),
    }
    for name, (source, message) in cases.items():
        path = _bench_file(tmp_path, card.device_path, source, str(videos["gripper"]))
        assert main(["run", "--bench", str(path), "--out", str(tmp_path / f"{name}.mcap")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and re.search(message, err[0]), err
        assert not (tmp_path / f"{name}.mcap").exists()  # refused before anything started


def test_a_card_that_is_not_there_is_a_fault_with_a_closed_recording(tmp_path: Path, videos: dict[str, Path],
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = _bench_file(tmp_path, "/dev/no-such-card", str(videos["overhead"]), str(videos["gripper"]))
    assert main(["run", "--bench", str(path), "--out", str(tmp_path / "gone.mcap")]) == 1
    err = capsys.readouterr().err
    assert "stopped at period 0: /dev/no-such-card:" in err and "Traceback" not in err
    rec = read_recording(tmp_path / "gone.mcap")
    assert any("/dev/no-such-card" in e.message.name or "no-such-card" in e.message.message
               for e in rec.messages["/events"])
    assert rec.summary is not None and json.loads(rec.summary["faults"])[0]["device"] == "/dev/no-such-card"


@pytest.mark.parametrize(("edit", "message"), [
    ({'clock = "realtime"': 'clock = "lockstep"'},
     r"bench\.clock: expected \"realtime\" on a physical bench \(it runs on the wall clock\), got 'lockstep'$"),
    ({"fx = 600.0": "fx = -1.0"}, r"bench\.cameras\.overhead\.fx: expected a value > 0\.0, got -1\.0$"),
    ({"cx = 320.0": "cx = 900.0"},
     r"bench\.cameras\.overhead\.cx: expected a principal point inside the 640x480 image, 0 <= cx < 640, got 900\.0$"),
    ({"distortion = [0.0, 0.0, 0.0, 0.0, 0.0]": 'distortion = ["a"]'},
     r"bench\.cameras\.overhead\.distortion\[0\]: expected a number, got 'a'$"),
    ({"distortion = [0.0, 0.0, 0.0, 0.0, 0.0]": "distortion = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"},
     r"bench\.cameras\.overhead\.distortion: expected a list of at most 5 items, got \[0\.0, "),
    ({"reference_pixel = [320.0, 320.0]": "reference_pixel = [320.0, 700.0]"},
     r"bench\.cameras\.gripper\.reference_pixel: expected a pixel \[u, v\] inside the 640x480 image, "
     r"got \[320\.0, 700\.0\]$"),
    ({"mount_above = 0.05": "mount_above = 0.05\nlens = 3"},
     r"bench\.cameras\.gripper\.lens: expected one of cx, cy, .*, got unknown key 'lens'$"),
    ({"latency_s = 0.0": "latency_s = -0.1"},
     r"bench\.cameras\.gripper\.latency_s: expected a value >= 0\.0, got -0\.1$"),
])
def test_bad_camera_keys_name_file_and_key(tmp_path: Path, edit: dict[str, str], message: str) -> None:
    path = _bench_file(tmp_path, "/dev/ttyUSB0", 0, 1, **edit)
    with pytest.raises(ConfigFileError, match=message):
        load_bench(path)


def test_camera_sources_follow_the_bench_kind(tmp_path: Path) -> None:
    physical = load_bench(_bench_file(tmp_path, "/dev/ttyUSB0", 0, "/dev/video2"))
    assert physical.overhead.source == 0 and physical.gripper.source == "/dev/video2"
    text = builtin_config("pulse_card_5dof.toml").read_text()
    emulated_with_source = tmp_path / "emu.toml"
    emulated_with_source.write_text(text.replace('source = ""', "source = 0", 1))
    with pytest.raises(ConfigFileError, match=r"emu\.toml: bench\.cameras\.overhead\.source: expected an empty source "
                                              r"\(an emulated bench renders its cameras\), got 0$"):
        load_bench(emulated_with_source)
    empty = tmp_path / "empty.toml"
    empty.write_text(_bench_file(tmp_path, "/dev/ttyUSB0", 0, 1).read_text().replace("source = 1", 'source = ""'))
    with pytest.raises(ConfigFileError, match=r"empty\.toml: bench\.cameras\.gripper\.source: expected the camera's "
                                              r"device index, path or URL on a physical bench, .*got ''$"):
        load_bench(empty)
    tangential = tmp_path / "tangential.toml"
    tangential.write_text(text.replace("distortion = [0.0, 0.0, 0.0, 0.0, 0.0]",
                                       "distortion = [0.1, 0.0, 0.01, 0.0, 0.0]", 1))
    with pytest.raises(ConfigFileError, match=r"tangential\.toml: bench\.cameras\.overhead\.distortion: expected k1 "
                                              r"and k2 only, .*what the emulated cameras model"):
        load_bench(tangential)


def test_latest_frame_camera_plays_a_file_at_its_frame_rate_and_reports_its_end(videos: dict[str, Path]) -> None:
    t0 = time.monotonic()
    with LatestFrameCamera.open(str(videos["gripper"])) as camera:  # 90 frames at 30 fps
        first = camera.read()
        elapsed = time.monotonic() - t0
        assert first.image.shape == (480, 640, 3)
        assert first.index <= elapsed * 30 + 2  # paced, never decoded ahead of the clock
        again = camera.read()
        assert again.index >= first.index and again.stamp >= first.stamp
        deadline = time.monotonic() + 20
        with pytest.raises(CameraError, match=r"end of stream"):
            while time.monotonic() < deadline:
                camera.read()
                time.sleep(0.05)
        assert camera.frames_grabbed == 90


def test_latest_frame_camera_names_a_missing_device() -> None:
    with pytest.raises(CameraError, match=r"^camera 97: cannot open \(no such device\)$"):
        LatestFrameCamera.open(97)
