"""Rerun replay of recorded sessions: `hil replay --save`, Rerun's own MCAP route, salvage, speed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.replay import write_synthetic_session
from hil.cli import main
from recordings.replay import Message, Session, build_blueprint, load_recording, replay_to_rerun

SECONDS, RATE = 5.0, 50.0
RERUN = str(Path(sys.executable).with_name("rerun"))


def _rerun(*args: str, tmp: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp / "xdg"), "RERUN_ANALYTICS": "off"}
    return subprocess.run([RERUN, *args], capture_output=True, text=True, env=env, timeout=60, check=False)


def _chunks(rrd: Path, tmp: Path) -> list[str]:
    """`rerun rrd print` lines: one per chunk, '... - /entity - data columns: [Archetype:field ...]'."""
    out = _rerun("rrd", "print", str(rrd), tmp=tmp)
    assert out.returncode == 0, out.stderr
    return [line for line in out.stdout.splitlines() if line.startswith("Chunk(")]


def _has(chunks: list[str], entity: str, column: str) -> bool:
    return any(f" - {entity} - " in c and column in c for c in chunks)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """A 5 s, 50 Hz, two-camera session recorded with the project's Recorder."""
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    return path, write_synthetic_session(path, seconds=SECONDS, rate_hz=RATE)


@pytest.fixture(scope="module")
def saved(session: tuple[Path, int], tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str], str]:
    """`hil replay RUN.mcap --save RUN.rrd` once: the .rrd, its chunk lines and the CLI's output."""
    path, _count = session
    tmp = tmp_path_factory.mktemp("saved")
    rrd = tmp / "run.rrd"
    out = subprocess.run([sys.executable, "-m", "hil", "replay", str(path), "--save", str(rrd)],
                         capture_output=True, text=True, timeout=60, check=False,
                         env={**os.environ, "XDG_CONFIG_HOME": str(tmp / "xdg"), "RERUN_ANALYTICS": "off"})
    assert out.returncode == 0, out.stderr
    return rrd, _chunks(rrd, tmp), out.stdout


def test_replay_save_writes_a_verified_rrd(saved: tuple[Path, list[str], str], session: tuple[Path, int],
                                           tmp_path: Path) -> None:
    rrd, _, stdout = saved
    assert stdout.strip() == f"wrote {rrd} ({session[1]} messages, 5.0 s)"
    verify = _rerun("rrd", "verify", str(rrd), tmp=tmp_path)
    assert verify.returncode == 0, verify.stderr


def test_replay_rrd_has_the_curated_entities(saved: tuple[Path, list[str], str]) -> None:
    _rrd, chunks, _out = saved
    for camera in ("overhead", "gripper"):
        assert _has(chunks, f"/cameras/{camera}", "EncodedImage:blob")
    for kind in ("commanded", "measured", "target"):
        assert _has(chunks, f"/joints/{kind}", "Scalars:scalars")
        assert _has(chunks, f"/joints/{kind}", "SeriesLines:names")
    for group in ("image_error", "reactive_velocity"):
        assert _has(chunks, f"/controller/{group}", "Scalars:scalars")
    assert _has(chunks, "/cameras/overhead/detections/detections_overhead", "Boxes2D:centers")
    assert _has(chunks, "/events/task", "TextLog:text")
    assert _has(chunks, "/events/supervisor", "TextLog:level")
    assert _has(chunks, "/world/base/link1/link2/link3/link4/link5/tool", "Transform3D:translation")
    assert _has(chunks, "/world/base/link1/link2/link3/link4/link5/tool/gripper_camera", "Transform3D:quaternion")
    assert _has(chunks, "/world/base/arm", "LineStrips3D:strips")
    assert _has(chunks, "/world/table", "Boxes3D:half_sizes")
    assert _has(chunks, "/world/objects", "Points3D:positions")
    assert any(" - /viewport - " in c for c in chunks), "the blueprint travels with the recording"
    # Time series went in as columns: one chunk of all 250 periods per series, not 250 chunks.
    assert any(" with 250 rows " in c and " - /joints/measured - " in c for c in chunks)


def test_rerun_mcap_convert_plots_our_joint_states_and_images(session: tuple[Path, int], tmp_path: Path) -> None:
    rrd = tmp_path / "converted.rrd"
    out = _rerun("mcap", "convert", str(session[0]), "-o", str(rrd), tmp=tmp_path)
    assert out.returncode == 0, out.stderr
    assert _rerun("rrd", "verify", str(rrd), tmp=tmp_path).returncode == 0
    chunks = _chunks(rrd, tmp_path)
    for kind in ("commanded", "measured", "target"):
        assert _has(chunks, f"/joints/{kind}/position", "Scalars:scalars")
    assert _has(chunks, "/camera/overhead/image", "EncodedImage:blob")
    assert _has(chunks, "/camera/gripper/image", "EncodedImage:blob")
    assert _has(chunks, "/controller/image_error", "Scalars:scalars")
    assert _has(chunks, "/events", "TextLog:text")
    assert _has(chunks, "/tf", "Transform3D:translation")


def test_truncated_recording_needs_recover_then_replays(session: tuple[Path, int], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    data = session[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rrd = tmp_path / "cut.rrd"

    assert main(["replay", str(cut), "--save", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "truncated" in err and "--recover" in err
    assert not rrd.exists()

    assert main(["replay", str(cut), "--save", str(rrd), "--recover"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"salvaged truncated {cut}: recovered ")
    salvaged = int(lines[0].split("recovered ")[1].split()[0])
    assert 0 < salvaged < session[1]
    assert lines[1].startswith(f"wrote {rrd} ({salvaged} messages, ")
    assert _rerun("rrd", "verify", str(rrd), tmp=tmp_path).returncode == 0
    chunks = _chunks(rrd, tmp_path)
    assert _has(chunks, "/cameras/overhead", "EncodedImage:blob")
    assert _has(chunks, "/joints/measured", "Scalars:scalars")


@pytest.mark.parametrize("content", [None, b"not an mcap file\n"])
def test_missing_or_foreign_file_is_one_line_exit_2(tmp_path: Path, content: bytes | None,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main(["replay", str(path), "--save", str(tmp_path / "run.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hil replay: ")
    assert ("no such file" if content is None else "not an MCAP file") in err


def test_without_display_the_viewer_route_says_use_save(session: tuple[Path, int], monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["replay", str(session[0])]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--save" in err


def test_a_viewer_that_fails_to_start_is_one_line_exit_1(session: tuple[Path, int], monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    import rerun as rr

    def no_viewer(**_kwargs: object) -> None:
        raise RuntimeError("Failed to find Rerun Viewer executable in PATH")

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rr, "spawn", no_viewer)
    assert main(["replay", str(session[0])]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot start the Rerun viewer" in err and "--save" in err


def test_replay_of_a_session_without_cameras_or_tf(tmp_path: Path) -> None:
    """Only what is there gets logged and laid out; the .rrd still verifies."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    events = [Message(i * 10_000_000, i, Log(level=Log.ERROR if i == 2 else Log.INFO, message=f"e{i}", name="driver"))
              for i in range(3)]
    stats = replay_to_rerun(Session({"/events": events}), save=tmp_path / "events.rrd")
    assert stats.messages == 3 and stats.duration_s == pytest.approx(0.02)
    assert "events/driver" in stats.entities and not any(e.startswith("cameras/") for e in stats.entities)
    assert _rerun("rrd", "verify", str(tmp_path / "events.rrd"), tmp=tmp_path).returncode == 0
    assert build_blueprint(stats.entities) is not None


def test_replay_covers_the_whole_session(session: tuple[Path, int], tmp_path: Path) -> None:
    # Speed is a benchmark figure (`hil bench replay`), not a timed test.
    stats = replay_to_rerun(load_recording(session[0]), save=tmp_path / "whole.rrd")
    assert stats.duration_s == pytest.approx(SECONDS - 1 / RATE)
    assert stats.messages == session[1]
