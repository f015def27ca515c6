"""The `hil` command as a user runs it: real processes, real ptys, exit codes and output."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers import make_driver

HIL = [sys.executable, "-m", "hil"]


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout)


def test_emulate_serves_a_second_process_until_interrupted(arm_entry: dict[str, Any]) -> None:
    proc = subprocess.Popen([*HIL, "emulate", "pulse-card", "--mode", "lockstep", "--corrupt", "0.05",
                             "--seed", "4"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        match = re.fullmatch(r"device: (/dev/pts/\d+)\n", first)
        assert match, first
        driver = make_driver({**arm_entry, "reply_timeout": 0.02}, match.group(1))
        driver.configure()
        driver.enable()
        target = np.radians([1.0, 2.0, 3.0, 4.0, 5.0])
        for _ in range(40):
            driver.write(target, 0.02)
        state = driver.read()
        assert np.allclose(state.positions, target, atol=2 * driver.joints[0].resolution + 0.05 * 0.02)
        retransmits = driver.counters.retransmits
        driver.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        stopped = re.search(r"pulse-card emulator stopped: (\d+) frames received.* (\d+) corrupted by injection", out)
        assert stopped, out
        assert int(stopped.group(2)) > 0 and retransmits > 0  # 5 % corruption was absorbed
    finally:
        if proc.poll() is None:
            proc.kill()


def test_demo_prints_commanded_measured_and_counters() -> None:
    result = _run("demo")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "protocol: requests=" in out and "retransmits=0" in out
    finals = re.findall(r"^\s+(\w+)\s+(-?\d+\.\d+)\s+(-?\d+\.\d+)\s+(-?\d+\.\d+)\s+(-?\d+)$", out, re.M)
    assert [f[0] for f in finals] == ["base", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]
    q_deg = 360 / 32000
    for _name, _commanded, measured, err_steps, counter in finals:
        # Measured is the card's counter times the step angle; the rest is the start-rate band.
        assert float(measured) == pytest.approx(int(counter) * q_deg, abs=1e-4)
        assert abs(float(err_steps)) <= 3.0


def test_bench_prints_round_trip_figures() -> None:
    result = _run("bench", "--quick", "--json", "pulse_card_roundtrip")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["benchmark"] == "pulse_card_roundtrip"
    assert figures["move_round_trips_per_s"] > 0 and figures["move_host_cpu_us"] > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["emulate", "pulse-card", "--axes", "9"], "argument --axes: invalid choice"),
        (["emulate", "dynamo"], "argument device: invalid choice"),
        (["emulate", "pulse-card", "--corrupt", "2"], "2 is not a probability in [0, 1]"),
        (["emulate", "bench", "--fps", "0"], "0 is not a frame rate in 1-240 fps"),
        (["emulate", "bench", "--seed", "-1"], "-1 is not a seed (an integer >= 0)"),
        (["emulate", "bench", "--bench", "/nonexistent/bench.toml"], "/nonexistent/bench.toml: no such file"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        (["demo", "--bench", "/nonexistent/bench.toml"], "/nonexistent/bench.toml: no such file"),
        (["bench", "nosuch"], "unknown benchmark nosuch"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2(args: list[str], message: str) -> None:
    result = _run(*args, timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_bad_bench_file_names_file_and_key(tmp_path: Path, repo_root_toml: str) -> None:
    bad = tmp_path / "bench.toml"
    bad.write_text(repo_root_toml.replace("lower = -1.571", "lower = 2.0", 1))
    result = _run("demo", "--bench", str(bad))
    assert result.returncode == 2
    assert "joints[1].lower: expected a value below upper (1.571), got 2.0" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    broken = tmp_path / "broken.toml"
    broken.write_text("[driver\n")
    result = _run("demo", "--bench", str(broken))
    assert result.returncode == 2 and "invalid TOML" in result.stderr


@pytest.fixture
def repo_root_toml() -> str:
    from hil.run.config_files import builtin_config

    return builtin_config("pulse_card_5dof.toml").read_text()


def test_demo_against_missing_device_fails_cleanly() -> None:
    result = _run("demo", "--device", "/dev/ttyNOPE")
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hil demo: /dev/ttyNOPE: cannot open serial port"), lines


def test_demo_on_a_real_time_card_paces_itself() -> None:
    """A real card runs on its own clock: the demo must pace its MOVEs, not flood the queue."""
    import io

    from hil.tools.demo import run_demo
    from sim_backends.pulse_card import PulseCardEmulator

    out = io.StringIO()
    with PulseCardEmulator(n_axes=6, mode="realtime") as emu:  # 5 joints and the gripper
        assert run_demo(device=emu.device_path, out=out) == 0
        counters = [emu.card.axes[i].position for i in range(5)]
    text = out.getvalue()
    assert "(real-time)" in text
    finals = re.findall(r"^\s+(\w+)\s+(-?\d+\.\d+)\s+(-?\d+\.\d+)\s+(-?\d+\.\d+)\s+-$", text, re.M)
    assert len(finals) == 5
    for (_name, _cmd, measured, err_steps), counter in zip(finals, counters, strict=True):
        assert abs(float(err_steps)) <= 3.0
        assert float(measured) == pytest.approx(counter * 360 / 32000, abs=1e-4)
