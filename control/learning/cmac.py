"""The classical CMAC (Albus 1975), the baseline of Pan et al. 2018 (Figs. 16-17).

The same input side as FCMAC-T-S (`control.learning.quantisation`: eq. 14, K shifted layers of
C-element blocks, one active hypercube per layer hashed to a row of that layer's table) but with
rectangular receptive fields: membership 1 inside the active block, so each layer contributes its
row's weight vector (M outputs) unweighted.

* output, Theta = sum_l w_l over the K active rows;
* learning (Albus's LMS rule), w_l += (eta / K) (Theta_d - Theta) for each active row, so one step
  moves the output by eta times its error (eta in (0, 2) is stable).

It trains with FCMAC-T-S's argument checks and epoch loop (`control.learning.table_model`), so the
comparison between the two differs only in the receptive fields and the consequents.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from control.learning.quantisation import InputLayout
from control.learning.table_model import HashedTableModel, check_targets, train_epochs, training_record


class Cmac(HashedTableModel):
    """CMAC model: `layout` inputs -> `outputs`, K tables of `memory` rows (a power of two) of M weights.

    `learning_rate` is eta of the rule above; 0.5 halves the error of a sample per visit, a
    compromise between speed and the interference between samples that share rows. `seed` keys the
    hypercube hash. The weights start at 0.
    """

    kind: ClassVar[str] = "cmac"

    def __init__(self, layout: InputLayout, outputs: tuple[str, ...], memory: int = 4096,
                 learning_rate: float = 0.5, seed: int = 0) -> None:
        super().__init__(layout, outputs, memory, learning_rate, seed)
        self._w = np.zeros((layout.layers * self.memory, len(self.outputs)))
        self._predict = self._compile_predict()

    @property
    def parameters(self) -> np.ndarray:
        """The weights as a writable view (K, memory, M): w[l, row] is layer l's weight vector for that hypercube."""
        return self._w.reshape(self.layout.layers, self.memory, len(self.outputs))

    def predict(self, e: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Theta (M,), the sum of the K active weight vectors, for one feature error e (N,) float64.

        Makes no array: every step writes into a preallocated buffer (numpy's iterator takes a few
        hundred bytes of scratch inside the reductions, freed within the call). Written into `out` (M,)
        when given, else into the model's own output buffer, which the next call overwrites (copy it to
        keep it). One caller at a time (the buffers are the model's). `e` is not checked: a wrong length
        raises numpy's broadcast error, values outside [V_L, V_U] are clipped, a NaN gives NaN outputs
        (with numpy's invalid-value RuntimeWarning).
        """
        return self._predict(e, out)

    def _compile_predict(self) -> Callable[[np.ndarray, np.ndarray | None], np.ndarray]:
        """The hot path: a closure over preallocated buffers, 11 numpy calls, each writing into one."""
        tables, k, n = self._tables, self.layout.layers, self.layout.n_inputs
        top, widths, y_low, y_high, offsets = tables.top, tables.widths, tables.y_low, tables.y_high, tables.offsets
        key_take, w_take = tables.key_table.take, self._w.take  # mode "clip": see FcmacTs._compile_predict
        subtract, divide, maximum, minimum, add = np.subtract, np.divide, np.maximum, np.minimum, np.add
        xor, total, dot, copyto = np.bitwise_xor.reduce, np.add.reduce, np.dot, np.copyto
        m = len(self.outputs)
        y = np.empty(n)
        row_values = np.empty(n)
        index = np.empty(n, dtype=np.intp)
        keys = np.empty((n, k), dtype=np.int64)
        rows = np.empty(k, dtype=np.intp)
        wk = np.empty((k + 1, m))  # the K active weight vectors, then y @ 0: 0, or NaN for a NaN input
        active, nan_row, zeros = wk[:k], wk[k], np.zeros((n, m))
        own = np.empty(m)

        def predict(e: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
            subtract(top, e, out=y)  # reversed element coordinate, clipped to [V_L, V_U]
            divide(y, widths, out=y)
            maximum(y, y_low, out=y)
            minimum(y, y_high, out=y)
            add(y, offsets, out=row_values)  # y + offset, truncated by the copy: the row of S_i (eq. 14)
            copyto(index, row_values, casting="unsafe")
            key_take(index, 0, keys, "clip")
            xor(keys, axis=0, out=rows)  # each layer's hypercube -> its row
            w_take(rows, 0, active, "clip")
            dot(y, zeros, out=nan_row)  # a NaN input would otherwise pick a valid row
            return total(wk, axis=0, out=own if out is None else out)

        return predict

    def _rows(self, inputs: np.ndarray) -> np.ndarray:
        """Flat rows (n, K) of checked inputs (n, N), with the hot path's arithmetic."""
        tables = self._tables
        keys = tables.key_table[tables.table_rows(tables.reversed_coordinate(inputs))]
        return np.bitwise_xor.reduce(keys, axis=1)

    def active_rows(self, e: ArrayLike) -> np.ndarray:
        """(K,): the row of each layer's table that e (N,) activates."""
        rows = self._rows(self.layout.check_vector(e))[0]
        return rows - np.arange(self.layout.layers) * self.memory

    def predict_batch(self, inputs: ArrayLike) -> np.ndarray:
        """Theta (n, M) for feature errors (n, N), vectorised (checked: finite, the layout's width)."""
        return self._w[self._rows(self.layout.check_inputs(inputs))].sum(axis=1)

    def _step(self, rows: np.ndarray, target: np.ndarray) -> np.ndarray:
        """One LMS step on flat rows (K,): w_l += (eta / K) gamma; returns gamma = Theta_d - Theta."""
        gamma = target - self._w[rows].sum(axis=0)
        self._w[rows] += (self.learning_rate / self.layout.layers) * gamma
        return gamma

    def update(self, e: ArrayLike, theta_d: ArrayLike) -> np.ndarray:
        """One learning step for the pair e (N,) -> theta_d (M,); returns gamma (M,), the error before it."""
        rows = self._rows(self.layout.check_vector(e))[0]
        return self._step(rows, check_targets(self.outputs, theta_d, 1)[0])

    def fit(self, inputs: ArrayLike, targets: ArrayLike, epochs: int = 50, shuffle_seed: int | None = 0,
            progress: Callable[[int, float], None] | None = None) -> list[float]:
        """Train on pairs (n, N) -> (n, M) for `epochs` passes; returns the training RMS after each epoch.

        Exactly the per-sample rule of `update` in `train_epochs`'s order; the rows are computed once.
        """
        features = self.layout.check_inputs(inputs)
        theta_d = check_targets(self.outputs, targets, len(features))
        rows = self._rows(features)
        history = train_epochs(lambda i: self._step(rows[i], theta_d[i]),
                               lambda: float(np.sqrt(np.mean((theta_d - self._w[rows].sum(axis=1)) ** 2))),
                               len(features), epochs, shuffle_seed, progress)
        self.training = training_record(len(features), history)
        return history
