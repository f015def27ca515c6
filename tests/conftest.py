"""Shared test set-up: deterministic hypothesis, quiet tool configs, bench fixtures."""

from __future__ import annotations

import re
from typing import Any

import pytest
from hypothesis import settings

settings.register_profile("bench", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("bench")


@pytest.fixture(autouse=True)
def _quiet_tools(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep tool configs (rerun writes one on first run) out of the user's home."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.getbasetemp() / "xdg"))
    monkeypatch.setenv("RERUN_ANALYTICS", "off")


@pytest.fixture
def arm_entry() -> dict[str, Any]:
    """The built-in 5-DOF pulse-card driver entry (a fresh copy per test)."""
    from hil.run.config_files import builtin_config, driver_entry, load_toml

    path = builtin_config("pulse_card_5dof.toml")
    return driver_entry(load_toml(path), path)


# --- the driver contract's count in the test output -------------------------------------------------
_CONTRACT_FILE = "test_driver_contract.py"
_BENCH_FILE_ID = re.compile(r"[\[-]([A-Za-z0-9_.]+?\.toml)(?=[\]-])")
_contract_benches = pytest.StashKey[list[str]]()


def _contract_bench(nodeid: str) -> str | None:
    """The bench file in a contract test's id (`...::test_x[bench.toml]`, `[bench.toml-fault]`), else None."""
    if not nodeid.split("::", 1)[0].endswith(_CONTRACT_FILE):
        return None
    match = _BENCH_FILE_ID.search(nodeid)
    return match.group(1) if match else None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Remember the contract's bench files in the order they are collected (the parametrization's)."""
    benches: list[str] = []
    for item in items:
        bench = _contract_bench(item.nodeid)
        if bench is not None and bench not in benches:
            benches.append(bench)
    config.stash[_contract_benches] = benches


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    """One line: the driver contract tests passed and failed, over how many drivers (bench files)."""
    by_outcome: dict[str, set[str]] = {}
    for key in ("passed", "failed", "error", "xfailed", "xpassed", "skipped"):  # not "deselected"
        for report in terminalreporter.stats.get(key, []):
            nodeid = getattr(report, "nodeid", "")
            if isinstance(nodeid, str) and _contract_bench(nodeid) is not None:
                by_outcome.setdefault(key, set()).add(nodeid)
    if not by_outcome:
        return
    failed = by_outcome.get("failed", set()) | by_outcome.get("error", set())
    passed = by_outcome.get("passed", set()) - failed  # passed its call, failed its teardown: failed
    ran = {_contract_bench(nodeid) for nodeids in by_outcome.values() for nodeid in nodeids} - {None}
    benches = config.stash.get(_contract_benches, [])
    shown = [bench for bench in benches if bench in ran] + sorted(ran - set(benches))
    terminalreporter.write_line(f"driver contract: {len(passed)} passed, {len(failed)} failed over "
                                f"{len(shown)} drivers ({', '.join(shown)})")
