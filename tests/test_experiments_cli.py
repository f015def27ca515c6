"""`hil experiment`: --list, bad names, the table and claim lines, --json, and a missing matplotlib."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from hil.cli import main
from hil.experiments import fig11
from hil.experiments.plotting import MISSING
from hil.tools.train_shapes import default_model_path, train_shapes


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An XDG cache holding a small Pan model where `default_model_path("pan")` looks for it."""
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(cache))
        assert train_shapes(default_model_path("pan"), 0, 4, "pan") == 0
    return cache


@pytest.fixture
def cached_model(cache_dir: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache_dir))
    path = default_model_path("pan")
    assert path.is_file()
    return path


def test_list_names_the_experiments_and_their_titles(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "--list"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split(None, 1) == ["fig11", fig11.TITLE]


@pytest.mark.parametrize(("args", "message"), [
    (["experiment", "fig99"], "hil experiment: unknown experiment 'fig99'; known: fig11, fig14, fig16, fig17"),
    (["experiment"], "hil experiment: name an experiment (fig11, fig14, fig16, fig17) or use --list"),
    (["experiment", "fig11", "--seed", "-1"], "hil experiment: --seed -1 is not a seed (an integer >= 0)"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(args) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [message] and captured.out == ""


def test_quick_run_prints_table_claims_and_plot(cached_model: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "fig11", "--quick", "--out", str(tmp_path / "exp")]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0] == "Fig. 11  S-FRA vs SVM-FRA (8 views per condition, seed 0)"
    assert str(cached_model) in lines[1]
    claims = [line for line in lines if line.startswith("claim: ")]
    assert len(claims) == 4 and all(line.endswith(": reproduced") for line in claims)
    assert lines[-1] == f"plot: {tmp_path / 'exp' / 'fig11.png'}" and (tmp_path / "exp" / "fig11.png").is_file()
    assert "training" not in captured.err and "fig11: interference: 8 views" in captured.err


def test_json_gives_name_title_figures_claims_and_plot(cached_model: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "fig11", "--quick", "--seed", "3", "--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"name", "title", "figures", "claims", "plot"}
    assert doc["name"] == "fig11" and doc["title"] == fig11.TITLE and doc["plot"] == str(tmp_path / "fig11.png")
    assert [set(c) for c in doc["claims"]] == [{"text", "holds"}] * 4 and all(c["holds"] for c in doc["claims"])
    assert doc["figures"]["interference.sfra.fp"] == 0 and doc["figures"]["interference.svm_fra.fp"] > 0


def test_without_matplotlib_the_table_is_printed_and_the_exit_code_is_1(
        cached_model: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")] + [
            "matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg"]:
        monkeypatch.setitem(sys.modules, name, None)  # `import matplotlib...` now raises ImportError
    assert main(["experiment", "fig11", "--quick", "--out", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert captured.out.startswith("Fig. 11  S-FRA vs SVM-FRA (8 views per condition, seed 0)\n")
    assert "claim:" not in captured.out and "plot:" not in captured.out
    assert captured.err.splitlines()[-1] == f"hil experiment: {MISSING}"
    assert MISSING == "matplotlib is not installed: pip install 'visual-servo-hil[plots]'"
    assert "Traceback" not in captured.err and not (tmp_path / "fig11.png").exists()
