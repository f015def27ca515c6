"""Shared test set-up: deterministic hypothesis, quiet tool configs, bench fixtures."""

from __future__ import annotations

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
