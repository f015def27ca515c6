"""What FCMAC-T-S and the CMAC share: the argument checks, the hashed tables' model shell, the epoch loop.

Both models map the same `InputLayout` through the same hashed hypercube tables
(`control.learning.quantisation.InputTables`) to `outputs`; they differ only in their receptive
fields and consequents. `HashedTableModel` holds what a model of either kind is made of (the
layout, the outputs, eta, the tables, the training record) and the parameter copy-in both need;
`train_epochs` is the epoch loop both train with, so a comparison of the two differs in nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from control.learning.quantisation import InputLayout, InputTables


def check_outputs(outputs: tuple[str, ...]) -> tuple[str, ...]:
    """The output names as a tuple of unique non-empty strings, else a one-line ValueError."""
    names = tuple(outputs)
    if not names or not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
        raise ValueError(f"outputs: expected a non-empty tuple of unique non-empty names, got {outputs!r}")
    return names


def check_learning_rate(learning_rate: float) -> float:
    """eta as a float > 0, else a one-line ValueError."""
    if not (isinstance(learning_rate, int | float) and math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate: expected a finite number > 0, got {learning_rate!r}")
    return float(learning_rate)


def check_targets(outputs: tuple[str, ...], targets: ArrayLike, samples: int) -> np.ndarray:
    """Targets as a finite float (samples, M) array, else a one-line ValueError."""
    array = np.asarray(targets, dtype=float)
    if array.ndim == 1:
        array = array[None, :]
    if samples == 0:
        raise ValueError("targets: no training pairs")
    if array.shape != (samples, len(outputs)):
        raise ValueError(f"targets: expected shape ({samples}, {len(outputs)}) for outputs {', '.join(outputs)}, "
                         f"got {np.shape(targets)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"targets: {int(np.sum(~np.isfinite(array)))} values are NaN or inf")
    return array


def check_epochs(epochs: int) -> int:
    """The epoch count as an int >= 0, else a one-line ValueError."""
    if isinstance(epochs, bool) or not isinstance(epochs, int | np.integer) or epochs < 0:
        raise ValueError(f"epochs: expected an integer >= 0, got {epochs!r}")
    return int(epochs)


class HashedTableModel:
    """The shell of a model on hashed hypercube tables: `layout` inputs -> `outputs`, K tables of
    `memory` rows (a power of two), learning rate eta, the hash `seed`; `parameters` is the
    subclass's writable view of its table arrays."""

    kind: ClassVar[str] = ""

    def __init__(self, layout: InputLayout, outputs: tuple[str, ...], memory: int, learning_rate: float,
                 seed: int) -> None:
        self.layout = layout
        self.outputs = check_outputs(outputs)
        self.learning_rate = check_learning_rate(learning_rate)
        self._tables = InputTables(layout, memory, seed)
        self.memory, self.seed = self._tables.hash.memory, self._tables.hash.seed
        #: free training record written by `fit` and kept by the model file (samples, epochs, final_rms, ...)
        self.training: dict[str, Any] = {}

    @property
    def parameters(self) -> np.ndarray:
        """The model's parameters as a writable view (the subclass's table arrays)."""
        raise NotImplementedError

    def set_parameters(self, values: ArrayLike) -> None:
        """Copy `values` (the shape of `parameters`) into the model (in place: the compiled hot path keeps
        its arrays)."""
        values = np.asarray(values, dtype=float)
        if values.shape != self.parameters.shape:
            raise ValueError(f"parameters: expected shape {self.parameters.shape}, got {values.shape}")
        self.parameters[...] = values


def training_record(samples: int, history: list[float]) -> dict[str, Any]:
    """The `training` dict a fit leaves on a model (and the model file keeps): samples, epochs, final_rms."""
    return {"samples": samples, "epochs": len(history), "final_rms": history[-1] if history else None}


def train_epochs(step: Callable[[int], object], training_rms: Callable[[], float], samples: int, epochs: int,
                 shuffle_seed: int | None, progress: Callable[[int, float], None] | None) -> list[float]:
    """The epoch loop both models train with: `step(i)` per sample, `training_rms()` after each epoch.

    The order is a fresh permutation each epoch from np.random.default_rng(shuffle_seed) (None keeps
    the data order); `progress(epoch, rms)` is called after each epoch. Returns the RMS per epoch.
    """
    epochs = check_epochs(epochs)
    order = np.arange(samples)
    rng = None if shuffle_seed is None else np.random.default_rng(shuffle_seed)
    history: list[float] = []
    for epoch in range(1, epochs + 1):
        if rng is not None:
            rng.shuffle(order)
        for i in order:
            step(i)
        rms = training_rms()
        history.append(rms)
        if progress is not None:
            progress(epoch, rms)
    return history
