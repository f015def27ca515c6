"""`hil emulate can` in a subprocess, for the tests that talk to it over socketcand from elsewhere."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEST_BENCH = Path(__file__).parent / "data" / "can_arm_6.toml"
DEVICE_LINE = re.compile(r"device: (socketcand:(127\.0\.0\.1):(\d+)/(\S+))")


def bench_args() -> list[str]:
    """The built-in tsai5 bench file once it exists (the default `--arm`), else the tests' own."""
    builtin = ROOT / "hil" / "configs" / "can_5dof.toml"
    return [] if builtin.exists() else ["--bench", str(TEST_BENCH)]


@dataclass
class EmulatedCan:
    proc: subprocess.Popen[str]
    device: str
    host: str
    port: int
    channel: str
    banner: str

    def interrupt(self, timeout: float = 20.0) -> tuple[int, str]:
        """SIGINT, then the exit code and the rest of what it printed."""
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out


@contextmanager
def emulate_can(*args: str) -> Iterator[EmulatedCan]:
    """Start `hil emulate can ARGS` and parse its first line, the device string (a contract)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "can", *bench_args(), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        match = DEVICE_LINE.fullmatch(first.strip())
        if match is None:
            proc.kill()
            _, err = proc.communicate(timeout=10)
            raise AssertionError(f"first line {first!r}, stderr {err!r}")
        banner = proc.stdout.readline().strip()
        yield EmulatedCan(proc, match.group(1), match.group(2), int(match.group(3)), match.group(4), banner)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
