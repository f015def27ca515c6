"""Pan's Fig. 11 reproduced on rendered work cells: S-FRA vs SVM-FRA precision and centroid bias,
the experiment registry and the plot helpers."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from hil.experiments import EXPERIMENTS, ExperimentResult, UnknownExperiment, experiment_title, fig11, run_experiment
from hil.experiments.plotting import SIZE_PX, bar_chart, line_plot
from hil.tools.train_shapes import default_model_path, train_shapes

SCENES = 4
"""Training scenes of the tests' Pan model: 28 samples; even 1 scene gives the same Fig. 11 numbers
(the SVM is not what limits SVM-FRA: every contour gets a label), 4 has every label several times."""


@pytest.fixture(scope="module")
def pan_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("model") / "pan.model"
    assert train_shapes(path, 0, SCENES, "pan") == 0
    return path


@pytest.fixture(scope="module")
def quick(pan_model: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[ExperimentResult, str]:
    progress = io.StringIO()
    result = fig11.run(tmp_path_factory.mktemp("out"), quick=True, seed=0, progress=progress, model=pan_model)
    return result, progress.getvalue()


def test_quick_run_reproduces_the_claims_with_these_numbers(quick: tuple[ExperimentResult, str]) -> None:
    result, progress = quick
    f = result.figures
    assert result.name == "fig11" and result.title == fig11.TITLE
    assert all(c.holds for c in result.claims) and len(result.claims) == 4, result.claims
    assert f["no_interference.views"] == f["interference.views"] == fig11.QUICK_VIEWS == 8
    for condition in ("no_interference", "interference"):
        assert f[f"{condition}.sfra.targets"] == 32
        assert f[f"{condition}.sfra.tp"] == 32 and f[f"{condition}.sfra.fp"] == 0  # every target, nothing else
        assert f[f"{condition}.sfra.bias_mean_px"] < 0.3 and f[f"{condition}.sfra.bias_max_px"] < 0.8
    # no interference: the image holds the four targets only, SVM-FRA is as precise
    assert f["no_interference.svm_fra.tp"] == 32 and f["no_interference.svm_fra.fp"] == 0
    # interference: cable and clutter contours get a shape label too; targets touching the cable merge with it
    assert f["interference.svm_fra.fp"] >= 8
    assert f["interference.svm_fra.precision"] < 0.75 and f["interference.svm_fra.recall"] < 0.75
    assert "no interference: 8 views" in progress and "interference: 8 views" in progress


def test_the_table_names_conditions_methods_and_counts(quick: tuple[ExperimentResult, str]) -> None:
    result, _progress = quick
    lines = result.table.splitlines()
    assert lines[0] == "Fig. 11  S-FRA vs SVM-FRA (8 views per condition, seed 0)"
    rows = [line.split()[-10:] for line in lines[3:7]]
    expected = [(c, m, label) for c in ("no_interference", "interference")
                for m, label in (("sfra", "S-FRA"), ("svm_fra", "SVM-FRA"))]
    for row, (condition, method, label) in zip(rows, expected, strict=True):
        f = {k.rsplit(".", 1)[1]: v for k, v in result.figures.items() if k.startswith(f"{condition}.{method}.")}
        assert row[:4] == [label, "32", str(f["tp"]), str(f["fp"])]
        assert row[5] == f"{f['precision']:.3f}" and row[7:] == [f"{f['bias_mean_px']:.2f}", "/",
                                                                  f"{f['bias_max_px']:.2f}"]
    assert "interference: views showing cable 8/8, clutter 8/8" in result.table
    assert "no interference: views showing cable 0/8, clutter 0/8, table edge 0/8" in result.table


def test_the_plot_is_a_png_of_the_fixed_size(quick: tuple[ExperimentResult, str]) -> None:
    result, _progress = quick
    assert result.plot.name == "fig11.png"
    image = cv2.imread(str(result.plot))
    assert image is not None and image.shape == (SIZE_PX[1], SIZE_PX[0], 3)
    assert image.std() > 10  # something is drawn


def test_the_same_seed_gives_the_same_figures(quick: tuple[ExperimentResult, str], pan_model: Path,
                                               tmp_path: Path) -> None:
    first, _progress = quick
    again = fig11.run(tmp_path, quick=True, seed=0, progress=None, model=pan_model)
    assert again.figures == first.figures and again.claims == first.claims
    assert again.table.splitlines()[2:] == first.table.splitlines()[2:]  # line 2 names the model file


def test_score_counts_wrong_labels_far_centroids_and_duplicates_as_false_positives() -> None:
    truth = {"red_triangle": ("triangle", (100.0, 100.0)), "green_circle": ("circle", (200.0, 100.0))}
    tally = fig11.Tally()
    detections = [SimpleNamespace(label="triangle", centroid=(100.3, 100.4)),  # TP, bias 0.5
                  SimpleNamespace(label="triangle", centroid=(100.1, 100.0)),  # the same target again: FP
                  SimpleNamespace(label="square", centroid=(200.0, 100.0)),  # wrong label: FP
                  SimpleNamespace(label="circle", centroid=(206.0, 100.0))]  # 6 px off: FP
    fig11.score(detections, truth, tally)  # type: ignore[arg-type]
    assert (tally.targets, tally.tp, tally.fp, tally.missed) == (2, 1, 3, 1)
    assert tally.biases == [pytest.approx(0.5)] and tally.precision == 0.25 and tally.recall == 0.5


def test_a_missing_default_model_is_trained_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(fig11, "TRAIN_SCENES", 1)
    progress = io.StringIO()
    model, path = fig11.load_model(None, progress)
    assert path == default_model_path("pan") and path.is_file() and model.label_set == "pan"
    assert f"fig11: no Pan shape model at {path}; training one" in progress.getvalue()
    assert "train-shapes: pan labels, seed 0, 1 scenes" in progress.getvalue()
    quiet = io.StringIO()
    fig11.load_model(None, quiet)  # now it is there
    assert quiet.getvalue() == ""


def test_the_registry_names_fig11_and_refuses_unknown_names(tmp_path: Path) -> None:
    assert EXPERIMENTS["fig11"] == "hil.experiments.fig11:run"
    assert experiment_title("fig11") == fig11.TITLE
    with pytest.raises(UnknownExperiment, match="unknown experiment 'fig99'; known: fig11") as info:
        run_experiment("fig99", tmp_path)
    assert isinstance(info.value, ValueError)


def test_plot_helpers_write_fixed_size_pngs_and_check_lengths(tmp_path: Path) -> None:
    x = np.arange(5.0)
    path = line_plot(tmp_path / "sub" / "line.png", x, {"a": x**2, "b": x}, title="t", xlabel="x", ylabel="y")
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (SIZE_PX[1], SIZE_PX[0], 3)
    bars = bar_chart(tmp_path / "bars.png", ["g1", "g2"], {"m1": [0.5, 1.0], "m2": [0.2, 0.9]}, ylim=(0, 1.2))
    assert bars.read_bytes() == bar_chart(tmp_path / "again.png", ["g1", "g2"],
                                          {"m1": [0.5, 1.0], "m2": [0.2, 0.9]}, ylim=(0, 1.2)).read_bytes()
    with pytest.raises(ValueError, match="series 'a' has 2 values for 5 x values"):
        line_plot(tmp_path / "bad.png", x, {"a": [1.0, 2.0]})
    with pytest.raises(ValueError, match="series 'm' has 1 values for 2 groups"):
        bar_chart(tmp_path / "bad.png", ["g1", "g2"], {"m": [1.0]})
