"""The bench-run package names no device, controller or plant kind: they come through registries.

A new arm kind is a driver, an emulated arm and a bench file; a new controller is a class and a
registry entry; neither touches hil/run/. These checks keep it so.
"""

from __future__ import annotations

import re
from pathlib import Path

RUN = Path(__file__).resolve().parents[1] / "hil" / "run"
#: the files of hil/run/ that register a kind by name (arm models; the built-in config files)
REGISTERING = {"arm_model.py", "builtin_files.py"}


def test_no_device_or_controller_name_in_the_bench_run_outside_its_registries() -> None:
    names = re.compile(r"pulse|dynamixel|tsai|can_arm", re.IGNORECASE)
    found = [f"{p.name}:{i}: {line.strip()}" for p in sorted(RUN.glob("*.py")) if p.name not in REGISTERING
             for i, line in enumerate(p.read_text().splitlines(), 1) if names.search(line)]
    assert not found, found


def test_the_loop_never_asks_whether_it_is_emulated() -> None:
    for name in ("loop.py", "telemetry.py"):
        assert not re.search(r"emulat", (RUN / name).read_text(), re.IGNORECASE), name
    for p in RUN.glob("*.py"):
        text = p.read_text()
        assert "emulator is None" not in text and "bench.emulated" not in text, p.name


def test_the_bench_run_imports_neither_the_emulated_bench_nor_the_cli() -> None:
    imports = re.compile(r"^\s*(from|import) hil\.(emulated|cli)\b", re.MULTILINE)
    assert [p.name for p in RUN.glob("*.py") if imports.search(p.read_text())] == []
