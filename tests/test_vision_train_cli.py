"""`hil train-shapes` end to end, as a user runs it: a real process writing a model that loads."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from control.vision.classifier import MODEL_VERSION, ShapeClassifier
from hil.tools.train_shapes import default_model_path

HIL = [sys.executable, "-m", "hil"]


def _run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=120, env=env)


def test_train_shapes_writes_a_model_that_loads_and_reports_counts_and_accuracy(tmp_path: Path) -> None:
    out = tmp_path / "models" / "pan.model"
    done = _run("train-shapes", "--out", str(out), "--seed", "3", "--scenes", "3", "--labels", "pan")
    assert done.returncode == 0, done.stderr
    assert re.search(r"pan labels, seed 3, 3 scenes \(9 views\): \d+ samples \(circle \d+, square \d+", done.stdout)
    assert re.search(r"held-out: 1 scenes, \d+ samples, accuracy \d+\.\d\d %", done.stdout)
    assert f"wrote {out}" in done.stdout
    model = ShapeClassifier.load(out, label_set="pan")
    assert model.seed == 3 and model.samples > 0


def test_default_path_is_under_the_cache_dir_and_bad_input_is_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    done = _run("train-shapes", "--scenes", "2", "--labels", "tsai", env=env)
    assert done.returncode == 0, done.stderr
    path = tmp_path / "cache" / "visual-servo-hil" / "shapes-tsai-v2.model"
    assert path.is_file() and f"wrote {path}" in done.stdout
    bad = _run("train-shapes", "--labels", "coco")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "invalid choice" in bad.stderr
    zero = _run("train-shapes", "--scenes", "0", "--out", str(tmp_path / "x"))
    assert zero.returncode == 2 and zero.stderr == "hil train-shapes: --scenes must be at least 1, got 0\n"


def test_default_model_path_follows_xdg_cache_home(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_model_path("pan") == tmp_path / "visual-servo-hil" / "shapes-pan-v2.model"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_model_path() == Path.home() / ".cache" / "visual-servo-hil" / "shapes-tsai-v2.model"
    from hil.cli.shapes import add_parser

    sub = argparse.ArgumentParser().add_subparsers()
    add_parser(sub)
    out = next(a for a in sub.choices["train-shapes"]._actions if a.dest == "out")
    assert f"shapes-LABELS-v{MODEL_VERSION}.model" in out.help  # the help does not import the classifier
