"""Pan et al. 2018, Fig. 11: S-FRA vs SVM-FRA, recognition precision and centroid bias.

Section V-B: four targets (red triangle, green circle, blue cross, yellow rectangle) lie on the
workbench; the camera on the arm sees them from different positions and angles, first with
nothing else in the image, then with interference (a cable, the table's edge, clutter). Both
recognisers run on the same images; P = TP / (TP + FP) (eq. 25), and the bias is the distance of
a recognised feature point (eq. 11 centroid) from the true one.

Here: rendered views of `pan_workcell(False)` and `pan_workcell(True)` from seeded random
gripper-camera poses (`random_view(rng, "pan")`, kept when all four targets are in full view, as
in Pan's images) under random lighting, blur and noise (`random_render_params`). Ground truth:
`project_centroids` (each target's projected outline) and `render_labels` (what else is in view).
A detection is a true positive when its label is its target's (the rectangle is the Pan label set's
"square") and its centroid lies within MATCH_PX of that target's true centroid, each target
matched once; anything else is a false positive. Targets never matched are "missed".
"""

from __future__ import annotations

import contextlib
import io
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from hil.experiments import Claim, ExperimentResult, finish

if TYPE_CHECKING:
    import numpy as np

    from control.vision.classifier import ShapeClassifier
    from sim_backends.pinhole import PinholeCamera
    from sim_backends.workcell.layout import WorkCell

NAME = "fig11"
TITLE = "Fig. 11: S-FRA vs SVM-FRA recognition precision and centroid bias, without and with interference"
VIEWS = 40
QUICK_VIEWS = 8
MATCH_PX = 5.0
"""A detection farther than this [px] from its target's true centroid is a false positive."""
MARGIN_PX = 3.0
"""A view is kept when every target's outline lies at least this far [px] inside the image."""
MAX_TRIES = 1000
"""Random poses drawn per kept view at most (about one in four is kept)."""
TRAIN_SCENES = 60
TRAIN_SEED = 0
"""The default Pan model, trained when missing: `hil train-shapes --labels pan` (60 scenes, seed 0)."""
CONDITIONS: tuple[tuple[str, str, bool], ...] = (
    ("no_interference", "no interference", False),
    ("interference", "interference", True),
)
"""(figure key, table name, `pan_workcell(interference)`)."""
METHODS: tuple[tuple[str, str], ...] = (("sfra", "S-FRA"), ("svm_fra", "SVM-FRA"))
"""(figure key, table name)."""
BIAS_BOUND_PX = 1.0
"""The claimed bound on S-FRA's largest centroid bias [px] (measured: about 0.6 px; the mean about 0.15 px)."""


@dataclass
class Tally:
    """One recogniser in one condition: targets in view, true and false positives, TP biases [px]."""

    targets: int = 0
    tp: int = 0
    fp: int = 0
    biases: list[float] = field(default_factory=list)

    @property
    def missed(self) -> int:
        return self.targets - self.tp

    @property
    def precision(self) -> float:
        from control.vision.sfra import precision

        return precision(self.tp, self.fp)

    @property
    def recall(self) -> float:
        return 1.0 if self.targets == 0 else self.tp / self.targets

    @property
    def bias_mean(self) -> float:
        return math.fsum(self.biases) / len(self.biases) if self.biases else math.nan

    @property
    def bias_max(self) -> float:
        return max(self.biases) if self.biases else math.nan


def _targets_in_full_view(cell: WorkCell, pose: np.ndarray, camera: PinholeCamera) -> bool:
    import numpy as np

    for target in cell.targets:
        outline = target.outline(48)
        px = camera.project_points(pose, np.column_stack([outline, np.zeros(len(outline))]))
        if not (np.isfinite(px).all() and (px >= MARGIN_PX).all()
                and (px[:, 0] <= camera.width - 1 - MARGIN_PX).all()
                and (px[:, 1] <= camera.height - 1 - MARGIN_PX).all()):
            return False
    return True


def views(cell: WorkCell, rng: np.random.Generator, count: int, camera: PinholeCamera) -> Iterator[np.ndarray]:
    """`count` poses from `random_view(rng, "pan")` that see every target of `cell` whole."""
    from hil.tools.shape_dataset import random_view

    for _ in range(count):
        for _try in range(MAX_TRIES):
            pose = random_view(rng, "pan")
            if _targets_in_full_view(cell, pose, camera):
                yield pose
                break
        else:
            raise RuntimeError(f"no random 'pan' view of {MAX_TRIES} sees all {len(cell.targets)} targets")


def score(detections: list, truth: dict[str, tuple[str, tuple[float, float]]], tally: Tally) -> None:
    """Add one view's detections to `tally`: each matches the nearest unmatched target of its label
    within MATCH_PX (a true positive, its distance a bias) or is a false positive."""
    free = dict(truth)
    tally.targets += len(truth)
    for d in detections:
        best: tuple[float, str] | None = None
        for name, (label, (u, v)) in free.items():
            dist = math.hypot(d.centroid[0] - u, d.centroid[1] - v)
            if label == d.label and dist <= MATCH_PX and (best is None or dist < best[0]):
                best = (dist, name)
        if best is None:
            tally.fp += 1
        else:
            tally.tp += 1
            tally.biases.append(best[0])
            del free[best[1]]


@dataclass
class Condition:
    """One condition's tallies per method and how many views showed each kind of interference."""

    views: int = 0
    tallies: dict[str, Tally] = field(default_factory=lambda: {key: Tally() for key, _ in METHODS})
    seen: dict[str, int] = field(default_factory=lambda: {"cable": 0, "clutter": 0, "table edge": 0})


def evaluate(model: ShapeClassifier, count: int, seed: int,
             progress: TextIO | None = None) -> dict[str, Condition]:
    """Both recognisers on `count` views of each condition (condition k's rng: default_rng([seed, k]))."""
    import numpy as np

    from control.vision.sfra import sfra, svm_fra
    from hil.tools.shape_dataset import PAN_SHAPE_LABELS, random_render_params
    from sim_backends.pinhole import PinholeCamera
    from sim_backends.workcell.layout import pan_workcell
    from sim_backends.workcell.render import project_centroids, render, render_labels

    recognisers: dict[str, Callable[..., list]] = {"sfra": sfra, "svm_fra": svm_fra}
    camera = PinholeCamera()
    out: dict[str, Condition] = {}
    for k, (key, name, interference) in enumerate(CONDITIONS):
        start = time.perf_counter()
        cell = pan_workcell(interference)
        labels_of = {t.name: PAN_SHAPE_LABELS[t.shape] for t in cell.targets}
        clutter = {c.name for c in cell.clutter}
        rng = np.random.default_rng([seed, k])
        result = out[key] = Condition()
        for pose in views(cell, rng, count, camera):
            image = render(cell, pose, camera, params=random_render_params(rng), rng=rng)
            centroids = project_centroids(cell, pose, camera)
            truth = {n: (labels_of[n], centroids[n]) for n in labels_of}
            for method, recognise in recognisers.items():
                score(recognise(image, model), truth, result.tallies[method])
            labels, names = render_labels(cell, pose, camera)
            present = {names[i] for i in np.unique(labels)}
            result.seen["cable"] += any(n.startswith("cable") for n in present)
            result.seen["clutter"] += bool(present & clutter)
            result.seen["table edge"] += "floor" in present
            result.views += 1
        if progress is not None:
            print(f"{NAME}: {name}: {count} views in {time.perf_counter() - start:.1f} s", file=progress)
    return out


def load_model(model: Path | None, progress: TextIO | None) -> tuple[ShapeClassifier, Path]:
    """The Pan shape model at `model`, or the default one (trained first when missing or stale)."""
    from control.vision.classifier import ModelError, ShapeClassifier
    from hil.tools.train_shapes import default_model_path, train_shapes

    if model is not None:
        return ShapeClassifier.load(model, "pan"), Path(model)
    path = default_model_path("pan")
    try:
        return ShapeClassifier.load(path, "pan"), path
    except ModelError as exc:
        reason = f"no Pan shape model at {path}" if not path.exists() else f"unusable Pan shape model ({exc})"
    if progress is not None:
        print(f"{NAME}: {reason}; training one (hil train-shapes --labels pan: {TRAIN_SCENES} scenes, "
              f"seed {TRAIN_SEED})", file=progress)
    log = io.StringIO()
    with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        code = train_shapes(path, TRAIN_SEED, TRAIN_SCENES, "pan")
    if progress is not None:
        progress.write(log.getvalue())
    if code != 0:
        last = (log.getvalue().strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"training the Pan shape model failed: {last}")
    return ShapeClassifier.load(path, "pan"), path


def _px(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.2f}"


def table(results: dict[str, Condition], count: int, seed: int, model_path: Path, samples: int) -> str:
    """The printed table of `evaluate`'s results."""
    lines = [f"Fig. 11  S-FRA vs SVM-FRA ({count} views per condition, seed {seed})",
             f"shape model {model_path} ({samples} samples); TP: right label, centroid within {MATCH_PX:g} px",
             f"{'condition':<18} {'method':<8} {'targets':>7} {'TP':>4} {'FP':>4} {'missed':>6} "
             f"{'precision':>9} {'recall':>6}  centroid bias mean/max [px]"]
    for key, name, _i in CONDITIONS:
        for method, label in METHODS:
            t = results[key].tallies[method]
            lines.append(f"{name:<18} {label:<8} {t.targets:>7} {t.tp:>4} {t.fp:>4} {t.missed:>6} "
                         f"{t.precision:>9.3f} {t.recall:>6.3f}  {_px(t.bias_mean)} / {_px(t.bias_max)}")
    for key, name, _i in CONDITIONS:
        c = results[key]
        seen = ", ".join(f"{what} {n}/{c.views}" for what, n in c.seen.items())
        lines.append(f"{name}: views showing {seen}")
    return "\n".join(lines)


def figures(results: dict[str, Condition]) -> dict[str, float]:
    """The headline numbers: `<condition>.<method>.<figure>` (bias only when there are true positives)."""
    out: dict[str, float] = {}
    for key, _name, _i in CONDITIONS:
        out[f"{key}.views"] = results[key].views
        for method, _label in METHODS:
            t = results[key].tallies[method]
            prefix = f"{key}.{method}"
            out.update({f"{prefix}.targets": t.targets, f"{prefix}.tp": t.tp, f"{prefix}.fp": t.fp,
                        f"{prefix}.precision": round(t.precision, 6), f"{prefix}.recall": round(t.recall, 6)})
            if t.biases:
                out[f"{prefix}.bias_mean_px"] = round(t.bias_mean, 6)
                out[f"{prefix}.bias_max_px"] = round(t.bias_max, 6)
    return out


def claims(results: dict[str, Condition]) -> tuple[Claim, ...]:
    """Pan's claims about Fig. 11, checked against the measurement."""
    def t(condition: str, method: str) -> Tally:
        return results[condition].tallies[method]

    worst = [t(c, "sfra").bias_max for c, _n, _i in CONDITIONS]
    return (
        Claim("S-FRA precision >= SVM-FRA precision, without and with interference",
              all(t(c, "sfra").precision >= t(c, "svm_fra").precision for c, _n, _i in CONDITIONS)),
        Claim("with interference S-FRA precision > SVM-FRA precision (colour verification removes the false "
              "positives)", t("interference", "sfra").precision > t("interference", "svm_fra").precision),
        Claim("S-FRA recognises all four targets in every view, without and with interference",
              all(t(c, "sfra").missed == 0 and t(c, "sfra").targets > 0 for c, _n, _i in CONDITIONS)),
        Claim(f"S-FRA centroids (eq. 11) within {BIAS_BOUND_PX:g} px of the true ones in every view (max bias), "
              "without and with interference", all(not math.isnan(b) and b < BIAS_BOUND_PX for b in worst)),
    )


def run(out_dir: Path, *, quick: bool = False, seed: int = 0, progress: TextIO | None = None,
        model: Path | None = None) -> ExperimentResult:
    """Fig. 11 on QUICK_VIEWS or VIEWS views per condition; writes `out_dir`/fig11.png."""
    from hil.experiments.plotting import bar_chart

    classifier, model_path = load_model(model, progress)
    count = QUICK_VIEWS if quick else VIEWS
    results = evaluate(classifier, count, seed, progress)
    text = table(results, count, seed, model_path, classifier.samples)
    series = {label: [results[c].tallies[m].precision for c, _n, _i in CONDITIONS] for m, label in METHODS}

    def draw() -> Path:
        return bar_chart(Path(out_dir) / f"{NAME}.png", [n for _k, n, _i in CONDITIONS], series,
                         title=f"Fig. 11 (a): recognition precision, {count} views per condition",
                         ylabel="precision TP / (TP + FP)", ylim=(0.0, 1.2), value_format="{:.3f}")

    return finish(NAME, TITLE, text, figures(results), claims(results), draw)
