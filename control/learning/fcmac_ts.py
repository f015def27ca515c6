"""FCMAC-T-S (Pan et al. 2018 section IV.B.3-C, Algorithm 1): fuzzy CMAC rules with Takagi-Sugeno outputs.

Maps the image feature error e (N inputs, e.g. 8 = 4 points x (u, v) pixel errors) to the joint
angle variation of one control step Theta (M outputs), learnt from (e -> Theta) pairs recorded from
IBVS runs. Layer l of the quantisation (`control.learning.quantisation`) contributes one fuzzy rule,
its active hypercube, with a row p_l of shape (N + 1, M) in that layer's hashed table:

* eq. 17, activation A_l(s) = prod_i mu_{B_il}(s_i) of the hypercube's triangular memberships (eq. 15),
  each raised by MEMBERSHIP_FLOOR so the sum of eq. 19 is never 0;
* eqs. 16/18, consequent w_l = p_l . s with s = [1, s_1 .. s_N], s_i = 2 (I_i - V_L) / (V_U - V_L) - 1
  of the clipped input: eq. 14's state variable before its rounding, scaled to [-1, 1] (an affine
  change of the paper's p_l). Eq. 15 evaluates mu(s_i) on I_i itself; using the rounded S_i here
  would make w_l a staircase of step dd (measured on the servo test map, dd = 10 px: training RMS
  0.10-0.11 of the target's std after 60 epochs, against 0.07-0.09 unrounded);
* eq. 19, Phi_l = A_l / sum_l A_l; eq. 20, Theta = sum_l Phi_l w_l;
* eqs. 21-24, gradient descent on E = gamma^2 / 2 with gamma = Theta_d - Theta: the gradient of eq. 20
  with respect to rule l's parameters is Phi_l s (as printed, eq. 24 sums A_l s over all rules,
  which is not that gradient), so p_l += eta * Phi_l * outer(s, gamma) for each active rule.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from control.learning.quantisation import MEMBERSHIP_FLOOR, InputLayout
from control.learning.table_model import HashedTableModel, check_targets, train_epochs, training_record

_BATCH = 1024  # rows per chunk in the batch paths (bounds the (n, K, N + 1, M + 1) gather)


@dataclass(frozen=True)
class ActiveRules:
    """The K rules one input fires: per layer its table row, eq. 17's A_l and eq. 19's Phi_l; eq. 16's s."""

    rows: np.ndarray  # (K,) row of layer l's table: parameters[l, rows[l]] is p_l
    activation: np.ndarray  # (K,) A_l
    phi: np.ndarray  # (K,) Phi_l = A_l / sum A_l
    s: np.ndarray  # (N + 1,) [1, s_1 .. s_N]


class FcmacTs(HashedTableModel):
    """FCMAC-T-S model: `layout` inputs -> `outputs`, K tables of `memory` rows (a power of two).

    `learning_rate` is eta of eq. 24. One step moves the output by eta * sum_l Phi_l^2 |s|^2 * gamma,
    with |s|^2 <= N + 1 and sum_l Phi_l^2 <= 1, so eta < 2 / (N + 1) never overshoots; 0.2 is the
    largest round value under that bound for N = 8. `seed` keys the hypercube hash (stored in the
    model file). The parameters start at 0 (every output 0 until trained).
    """

    kind: ClassVar[str] = "fcmac_ts"

    def __init__(self, layout: InputLayout, outputs: tuple[str, ...], memory: int = 4096,
                 learning_rate: float = 0.2, seed: int = 0) -> None:
        super().__init__(layout, outputs, memory, learning_rate, seed)
        n_inputs, n_outputs = layout.n_inputs, len(self.outputs)
        #: p_l per flat row l * memory + row, with a column M that is 1 on the s_0 row: the matmul of
        #: eq. 20 then also yields sum_l A_l (the denominator) and the hot path saves one reduction
        self._p = np.zeros((layout.layers * self.memory, n_inputs + 1, n_outputs + 1))
        self._p[:, 0, n_outputs] = 1.0
        self._head = self._tables.half_block * (1.0 + MEMBERSHIP_FLOOR)
        self._predict = self._compile_predict()

    # --- parameters ---------------------------------------------------------------------------------

    @property
    def parameters(self) -> np.ndarray:
        """p as a writable view (K, memory, N + 1, M): p[l, row] is rule p_l of eq. 18 for that hypercube."""
        k, n, m = self.layout.layers, self.layout.n_inputs, len(self.outputs)
        return self._p.reshape(k, self.memory, n + 1, m + 1)[..., :m]

    # --- the servo hot path -------------------------------------------------------------------------

    def predict(self, e: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Theta (M,) of eq. 20 for one feature error e (N,) float64, for the servo loop.

        Makes no array: every step writes into a preallocated buffer (numpy's iterator takes ~2 KB of
        scratch inside the broadcasts and reductions, freed within the call). Written into `out` (M,)
        when given, else into the model's own output buffer, which the next call overwrites (copy it to
        keep it). One caller at a time (the buffers are the model's). `e` is not checked: a wrong length
        raises numpy's broadcast error, values outside [V_L, V_U] are clipped, a NaN gives NaN outputs
        (with numpy's invalid-value RuntimeWarning).
        """
        return self._predict(e, out)

    def _compile_predict(self) -> Callable[[np.ndarray, np.ndarray | None], np.ndarray]:
        """The hot path: a closure over preallocated buffers, 18 numpy calls, each writing into one."""
        tables, layout = self._tables, self.layout
        k, n, m = layout.layers, layout.n_inputs, len(self.outputs)
        top, widths, y_low, y_high, offsets = tables.top, tables.widths, tables.y_low, tables.y_high, tables.offsets
        s_scale, s_offset, head = tables.s_scale, tables.s_offset, self._head
        # ndarray.take, not np.take (a Python wrapper, ~0.5 us more), and mode "clip": "wrap" reaches a
        # negative index by repeated addition, which never ends for the index a NaN input casts to
        table_take, p_take = tables.table.take, self._p.take
        subtract, divide, maximum, minimum, add = np.subtract, np.divide, np.maximum, np.minimum, np.add
        absolute, multiply, product, xor, dot = np.abs, np.multiply, np.multiply.reduce, np.bitwise_xor.reduce, np.dot
        copyto = np.copyto  # a float-to-int copy: cheaper than a casting ufunc, which needs numpy's buffered iterator
        y = np.empty(n)
        y_column = y[:, None]
        row_values = np.empty(n)
        index = np.empty(n, dtype=np.intp)
        g = np.empty((n, 2 * k))
        centres = g[:, :k]
        keys = g[:, k:].view(np.int64)
        s = np.ones(n + 1)  # [1, s_1 .. s_N], s_0 never overwritten
        s_inputs = s[1:]
        rows = np.empty(k, dtype=np.intp)
        h = np.empty((n, k))
        act = np.empty(k)
        act_column = act[:, None]
        rule_inputs = np.empty((k, n + 1))
        rule_inputs_flat = rule_inputs.reshape(-1)
        pk = np.empty((k, n + 1, m + 1))
        pk_flat = pk.reshape(-1, m + 1)
        raw = np.empty(m + 1)
        numerator, denominator = raw[:m], raw[m:]
        own = np.empty(m)

        def predict(e: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
            subtract(top, e, out=y)  # reversed element coordinate, clipped to [V_L, V_U]
            divide(y, widths, out=y)
            maximum(y, y_low, out=y)
            minimum(y, y_high, out=y)
            add(y, offsets, out=row_values)  # y + offset, truncated by the copy: the row of S_i (eq. 14)
            copyto(index, row_values, casting="unsafe")
            table_take(index, 0, g, "clip")  # block centres and hash keys, K each
            xor(keys, axis=0, out=rows)  # Fig. 6: each layer's hypercube -> its row
            subtract(y_column, centres, out=h)  # eq. 15 times C/2: C/2 (1 + floor) - |x - c|
            absolute(h, out=h)
            subtract(head, h, out=h)
            product(h, axis=0, out=act)  # eq. 17 times (C/2)^N, which eq. 19 cancels
            multiply(y, s_scale, out=s_inputs)  # eq. 16's s_i, scaled to [-1, 1]
            add(s_inputs, s_offset, out=s_inputs)
            p_take(rows, 0, pk, "clip")  # p_l of the K active rules
            multiply(act_column, s, out=rule_inputs)  # A_l s
            dot(rule_inputs_flat, pk_flat, out=raw)  # [sum_l A_l p_l . s, sum_l A_l]
            return divide(numerator, denominator, out=own if out is None else out)  # eqs. 19-20

        return predict

    # --- batch paths and learning -------------------------------------------------------------------

    def _features(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flat rows (n, K), A_l times (C/2)^N (n, K) and s (n, N + 1) of checked inputs (n, N).

        The hot path's arithmetic, batched: the same tables, the same operations in the same order.
        """
        tables, k = self._tables, self.layout.layers
        y = tables.reversed_coordinate(inputs)
        g = tables.table[tables.table_rows(y)]
        act = np.multiply.reduce(self._head - np.abs(y[:, :, None] - g[:, :, :k]), axis=1)
        rows = np.bitwise_xor.reduce(g[:, :, k:].view(np.int64), axis=1)
        return rows, act, tables.consequent_inputs(y)

    def _rule_inputs(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat rows (n, K) and Phi_l s (n, K, N + 1): everything of a sample that does not depend on p."""
        rows, act, s = self._features(inputs)
        phi = act / act.sum(axis=1, keepdims=True)
        return rows, phi[:, :, None] * s[:, None, :]

    def _outputs(self, rows: np.ndarray, rule_inputs: np.ndarray) -> np.ndarray:
        """Theta (n, M) of eq. 20 from rows (n, K) and Phi_l s (n, K, N + 1), in chunks."""
        m = len(self.outputs)
        theta = np.empty((len(rows), m))
        for start in range(0, len(rows), _BATCH):
            r, q = rows[start:start + _BATCH], rule_inputs[start:start + _BATCH]
            pk = self._p[r].reshape(len(r), -1, m + 1)
            theta[start:start + _BATCH] = np.matmul(q.reshape(len(r), 1, -1), pk)[:, 0, :m]
        return theta

    def predict_batch(self, inputs: ArrayLike) -> np.ndarray:
        """Theta (n, M) for feature errors (n, N), vectorised (checked: finite, the layout's width)."""
        features = self.layout.check_inputs(inputs)
        theta = np.empty((len(features), len(self.outputs)))
        for start in range(0, len(features), _BATCH):
            rows, q = self._rule_inputs(features[start:start + _BATCH])
            theta[start:start + _BATCH] = self._outputs(rows, q)
        return theta

    def rules(self, e: ArrayLike) -> ActiveRules:
        """The K rules e (N,) fires: rows of each layer's table, A_l (eq. 17), Phi_l (eq. 19) and s (eq. 16)."""
        rows, act, s = self._features(self.layout.check_vector(e))
        activation = act[0] / self._tables.half_block ** self.layout.n_inputs
        local = rows[0] - np.arange(self.layout.layers) * self.memory
        return ActiveRules(rows=local, activation=activation, phi=act[0] / act[0].sum(), s=s[0])

    def _step(self, rows: np.ndarray, rule_inputs: np.ndarray, target: np.ndarray) -> np.ndarray:
        """One eq. 24 step on flat rows (K,) with Phi_l s (K, N + 1); returns gamma = Theta_d - Theta."""
        m = len(self.outputs)
        pk = self._p[rows]
        gamma = target - rule_inputs.reshape(-1) @ pk.reshape(-1, m + 1)[:, :m]
        pk[:, :, :m] += (self.learning_rate * rule_inputs)[:, :, None] * gamma
        self._p[rows] = pk
        return gamma

    def update(self, e: ArrayLike, theta_d: ArrayLike) -> np.ndarray:
        """One learning step (eq. 24, corrected): p_l += eta Phi_l(s) outer(s, gamma); returns gamma (M,)."""
        rows, q = self._rule_inputs(self.layout.check_vector(e))
        return self._step(rows[0], q[0], check_targets(self.outputs, theta_d, 1)[0])

    def fit(self, inputs: ArrayLike, targets: ArrayLike, epochs: int = 50, shuffle_seed: int | None = 0,
            progress: Callable[[int, float], None] | None = None) -> list[float]:
        """Train on pairs (n, N) -> (n, M) for `epochs` passes; returns the training RMS after each epoch.

        Exactly the per-sample rule of `update` (`train_epochs` gives the order and the RMS). What
        does not depend on p (rows, Phi_l s) is computed once, vectorised, so each sample costs a
        gather, a dot and a scatter.
        """
        features = self.layout.check_inputs(inputs)
        theta_d = check_targets(self.outputs, targets, len(features))
        rows, q = self._rule_inputs(features)
        history = train_epochs(lambda i: self._step(rows[i], q[i], theta_d[i]),
                               lambda: float(np.sqrt(np.mean((theta_d - self._outputs(rows, q)) ** 2))),
                               len(features), epochs, shuffle_seed, progress)
        self.training = training_record(len(features), history)
        return history
