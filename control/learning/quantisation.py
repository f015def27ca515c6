"""The input side shared by FCMAC-T-S and CMAC (Pan et al. 2018 section IV.B.1-2, Figs. 5-6).

Pipeline for one input vector I (N values, e.g. 8 pixel errors of 4 feature points):

* clip each I_i to [V_L, V_U] (values outside the trained range count as the nearest edge);
* eq. 14, the state variable S_i = ceil((I_i - V_L) / dd): element S_i covers
  (V_L + (S_i - 1) dd, V_L + S_i dd]; S_i = 0 only at I_i = V_L, which belongs to element 1;
* blocks (Fig. 5): K layers, each cut into blocks of C elements, layer k (0..K-1) shifted by
  k elements. With 0-based element m = max(S_i, 1) - 1, block j of layer k holds elements
  [j C - k, (j + 1) C - k), so it spans [V_L + (j C - k) dd, V_L + ((j + 1) C - k) dd] and the
  active block of element m on layer k is j = (m + k) // C. Layer k's block 0 starts k elements
  below V_L. Every element lies in exactly one block per layer, so K blocks contain it, and the
  blocks of adjacent layers overlap by C - 1 elements (K = 3, C = 5 is Fig. 5's picture);
* eq. 15, a symmetric triangular membership on each active block [a, b]: 1 at the centre, 0 at
  the edges and outside;
* hypercubes (Fig. 6): only blocks of the same layer combine, so each layer has one active
  hypercube, the tuple (j_1, ..., j_N) of its active blocks, and it is hashed to a row of that
  layer's weight table (`HypercubeHash`).

K <= C is required: the shifts k and k + C give the same blocks. Then two layers never share a
block edge, so each input is at an edge (membership 0) on at most one layer; the product of eq.
17 can still vanish on every layer once N >= K, which the models handle (see MEMBERSHIP_FLOOR).

`InputTables` is the hot path's form of all this: everything above that depends only on S_i is
tabulated per input and layer, so one `take` turns a clipped input into its K block centres and
K hash keys per input. The functions below are the readable reference the tests hold it to.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

#: added to each active membership before the product of eq. 17 (so A_l = prod (mu + floor) > 0):
#: eq. 19 divides by sum_l A_l, which is 0 when every layer has one input exactly on a block edge
MEMBERSHIP_FLOOR = 1e-9


def _per_input(field: str, value: float | Sequence[float], n: int) -> tuple[float, ...]:
    """One float per input from a scalar or an n-sequence, finite, else a one-line ValueError."""
    try:
        if isinstance(value, int | float | np.number):
            values: tuple[float, ...] = (float(value),) * n
        else:
            values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"InputLayout.{field}: expected a number or {n} numbers, got {value!r}") from None
    if len(values) != n:
        raise ValueError(f"InputLayout.{field}: expected {n} values (one per input), got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"InputLayout.{field}: values must be finite, got {values}")
    return values


@dataclass(frozen=True)
class InputLayout:
    """The controller's input domain: names, ranges [V_L, V_U], element width dd, K and C (eqs. 14-15).

    `lower`, `upper` and `element_width` take one value for all inputs or one per input; they are
    stored as tuples. Defaults suit pixel errors of a 640 x 480 image: C = 16 elements of dd = 10 px
    make 160 px receptive fields (a few blocks per input, so new servo runs mostly fall in
    hypercubes that training visited: on the tests' servo runs FCMAC-T-S's error on new runs is 0.38
    of the target's std, against 0.85 with 80 px and 1.04 with 32 px fields), and K = 8 layers
    spread the block edges over 80 px (the hot path's cost grows with K).
    """

    names: tuple[str, ...]
    lower: float | tuple[float, ...]
    upper: float | tuple[float, ...]
    element_width: float | tuple[float, ...] = 10.0
    layers: int = 8
    block_elements: int = 16

    def __post_init__(self) -> None:
        names = tuple(self.names)
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"InputLayout.names: expected a non-empty tuple of non-empty strings, got {self.names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"InputLayout.names: duplicate names in {names}")
        n = len(names)
        lower = _per_input("lower", self.lower, n)
        upper = _per_input("upper", self.upper, n)
        width = _per_input("element_width", self.element_width, n)
        if any(lo >= hi for lo, hi in zip(lower, upper, strict=True)):
            raise ValueError(f"InputLayout.upper: each upper bound must exceed its lower bound, got {lower} .. {upper}")
        if any(w <= 0.0 for w in width):
            raise ValueError(f"InputLayout.element_width: must be > 0, got {width}")
        for field in ("layers", "block_elements"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"InputLayout.{field}: expected an integer >= 1, got {value!r}")
        if self.layers > self.block_elements:
            raise ValueError(f"InputLayout.layers: must be <= block_elements ({self.block_elements}); "
                             f"layers k and k + C would repeat the same blocks, got {self.layers}")
        for field, value in (("names", names), ("lower", lower), ("upper", upper), ("element_width", width),
                             ("layers", int(self.layers)), ("block_elements", int(self.block_elements))):
            object.__setattr__(self, field, value)

    @property
    def n_inputs(self) -> int:
        """N, the dimension of the input (and state) space."""
        return len(self.names)

    @property
    def lower_bounds(self) -> np.ndarray:
        """V_L per input (N,)."""
        return np.array(self.lower, dtype=float)

    @property
    def upper_bounds(self) -> np.ndarray:
        """V_U per input (N,)."""
        return np.array(self.upper, dtype=float)

    @property
    def widths(self) -> np.ndarray:
        """dd per input (N,)."""
        return np.array(self.element_width, dtype=float)

    @property
    def elements(self) -> np.ndarray:
        """Elements per input (N,) int: the state variable of V_U, ceil((V_U - V_L) / dd) (eq. 14)."""
        return np.ceil((self.upper_bounds - self.lower_bounds) / self.widths).astype(np.int64)

    @property
    def blocks_per_layer(self) -> np.ndarray:
        """(K, N) int: blocks of layer k that hold at least one element of input i, j = 0 .. (n_i - 1 + k) // C."""
        k = np.arange(self.layers)[:, None]
        return (self.elements[None, :] - 1 + k) // self.block_elements + 1

    def check_inputs(self, inputs: ArrayLike) -> np.ndarray:
        """`inputs` as a float (n, N) array (one row for a (N,) vector), finite, else a one-line ValueError."""
        array = np.asarray(inputs, dtype=float)
        if array.ndim == 1:
            array = array[None, :]
        if array.ndim != 2 or array.shape[1] != self.n_inputs:
            raise ValueError(f"inputs: expected shape (n, {self.n_inputs}) for inputs {', '.join(self.names)}, "
                             f"got {np.shape(inputs)}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"inputs: {int(np.sum(~np.isfinite(array)))} values are NaN or inf")
        return array

    def check_vector(self, e: ArrayLike) -> np.ndarray:
        """One input vector e (N,) as a checked (1, N) array, else a one-line ValueError."""
        if np.ndim(e) != 1:
            raise ValueError(f"inputs: expected one vector of {self.n_inputs} values, got shape {np.shape(e)}")
        return self.check_inputs(e)


def clip_inputs(layout: InputLayout, inputs: ArrayLike) -> np.ndarray:
    """Inputs (..., N) clipped to [V_L, V_U]: out-of-range values are quantised as the nearest edge."""
    return np.clip(np.asarray(inputs, dtype=float), layout.lower_bounds, layout.upper_bounds)


def state_variables(layout: InputLayout, inputs: ArrayLike) -> np.ndarray:
    """Eq. 14, S_i = ceil((I_i - V_L) / dd) after clipping (..., N) int; 0 only at I_i = V_L."""
    clipped = clip_inputs(layout, inputs)
    return np.ceil((clipped - layout.lower_bounds) / layout.widths).astype(np.int64)


def element_indices(layout: InputLayout, inputs: ArrayLike) -> np.ndarray:
    """0-based element m = max(S_i, 1) - 1 of each input (..., N): V_L itself joins the first element."""
    return np.maximum(state_variables(layout, inputs), 1) - 1


def active_blocks(layout: InputLayout, inputs: ArrayLike) -> np.ndarray:
    """(..., K, N) int: j = (m + k) // C, the block of layer k that holds element m of each input."""
    m = element_indices(layout, inputs)[..., None, :]
    k = np.arange(layout.layers)[:, None]
    return (m + k) // layout.block_elements


def block_span(layout: InputLayout, layer: int | ArrayLike, block: int | ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(a, b), block j of layer k in input units (broadcast against (N,)): V_L + (j C - k) dd, + C dd."""
    c, width = layout.block_elements, layout.widths
    a = layout.lower_bounds + (np.asarray(block) * c - np.asarray(layer)) * width
    return a, a + c * width


def triangular_membership(values: ArrayLike, a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Eq. 15, the symmetric triangle on [a, b]: 1 at (a + b) / 2, 0 at a, b and outside (elementwise)."""
    values, a, b = np.asarray(values, dtype=float), np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    half = (b - a) / 2.0
    return np.clip(1.0 - np.abs(values - (a + b) / 2.0) / half, 0.0, 1.0)


def active_memberships(layout: InputLayout, inputs: ArrayLike) -> np.ndarray:
    """(..., K, N): eq. 15 of each clipped input on its active block of each layer (the K grades of Fig. 5)."""
    clipped = clip_inputs(layout, inputs)
    k = np.arange(layout.layers)[:, None]
    a, b = block_span(layout, k, active_blocks(layout, clipped))
    return triangular_membership(clipped[..., None, :], a, b)


# --- the hypercube hash -------------------------------------------------------------------------------

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 (Steele, Lea, Flood 2014) of a uint64 array: x + golden gamma, then its finaliser."""
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


class HypercubeHash:
    """Layer l's active hypercube (j_1, ..., j_N) -> a row of a table of K * memory rows (Fig. 6).

    Tabulation hashing: row = l * memory + (T_l1[j_1] xor ... xor T_lN[j_N]) with T_li[j] the low
    log2(memory) bits of splitmix64(splitmix64(splitmix64(splitmix64(seed) ^ l) ^ i) ^ j). Fixed
    and deterministic (no Python hash()): the model file stores `seed`. `memory` must be a power
    of two. Two distinct hypercubes of a layer share a row with probability 1 / memory; a
    hypercube space of (blocks per input)^N cannot be stored for N = 8.
    """

    def __init__(self, layout: InputLayout, memory: int, seed: int) -> None:
        if isinstance(memory, bool) or not isinstance(memory, int | np.integer) or memory < 1 or memory & (memory - 1):
            raise ValueError(f"memory: rows per layer must be a power of two >= 1, got {memory!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**64:
            raise ValueError(f"seed: expected an integer in [0, 2**64), got {seed!r}")
        self.layout, self.memory, self.seed = layout, int(memory), int(seed)
        blocks = int(layout.blocks_per_layer.max())
        layer = np.arange(layout.layers, dtype=np.uint64)[:, None, None]
        column = np.arange(layout.n_inputs, dtype=np.uint64)[None, :, None]
        block = np.arange(blocks, dtype=np.uint64)[None, None, :]
        z = _splitmix64(np.array([self.seed], dtype=np.uint64))
        z = _splitmix64(_splitmix64(_splitmix64(z ^ layer) ^ column) ^ block)
        keys = (z & np.uint64(self.memory - 1)).astype(np.int64)
        keys[:, 0, :] += (np.arange(layout.layers, dtype=np.int64) * self.memory)[:, None]  # the layer's table
        #: (K, N, blocks) int64; XOR over inputs keeps input 0's layer offset (the others are < memory)
        self.keys = keys

    def rows(self, blocks: ArrayLike) -> np.ndarray:
        """(..., K) flat rows l * memory + hash of the active blocks (..., K, N) of `active_blocks`."""
        blocks = np.asarray(blocks, dtype=np.int64)
        layout = self.layout
        layer = np.arange(layout.layers)[:, None]
        column = np.arange(layout.n_inputs)[None, :]
        return np.bitwise_xor.reduce(self.keys[layer, column, blocks], axis=-1)


# --- the hot path's tables ----------------------------------------------------------------------------


class InputTables:
    """What quantisation gives a model per call, precomputed so one `take` does most of it.

    The models work in the reversed element coordinate y_i = (T_i - I_i) / dd with T_i = V_L + n_i dd,
    clipped to [(T_i - V_U) / dd, n_i]: y_i = n_i - x_i for x_i = (I_i - V_L) / dd, so the float-to-int
    truncation floor(y_i) = n_i - ceil(x_i) = n_i - S_i (eq. 14) needs no np.ceil. Row
    int(y_i + offsets[i]) = i R + floor(y_i) of `table` (R = max n_i + 1 rows per input) holds:

    * columns 0..K-1, n_i - c_k with c_k = (j + 1/2) C - k the centre of the active block j of layer
      k (element units), so |y_i - table| = |x_i - c_k| and C/2 - |x_i - c_k| is (C/2) mu of eq. 15;
    * columns K..2K-1, the hash keys T_ki[j] of `HypercubeHash` as raw 64-bit patterns (`take`
      copies bytes; the model reads them through an int64 view). `key_table` holds them as int64.

    `s_scale * y + s_offset` is the consequent input of eq. 16, s_i = 2 (I_i - V_L) / (V_U - V_L) - 1
    for the clipped input: the state variable before eq. 14 rounds it, scaled to [-1, 1].
    """

    def __init__(self, layout: InputLayout, memory: int, seed: int) -> None:
        self.layout = layout
        self.hash = HypercubeHash(layout, memory, seed)
        n_layers, n_inputs, c = layout.layers, layout.n_inputs, layout.block_elements
        elements, widths = layout.elements, layout.widths
        self.top = layout.lower_bounds + elements * widths
        self.widths = widths
        self.y_low = (self.top - layout.upper_bounds) / widths
        self.y_high = elements.astype(float)
        span = layout.upper_bounds - layout.lower_bounds
        self.s_scale = -2.0 * widths / span
        self.s_offset = 2.0 * elements * widths / span - 1.0
        self.half_block = c / 2.0
        stride = int(elements.max()) + 1
        states = np.clip(elements[:, None] - np.arange(stride)[None, :], 0, None)  # (N, R); r > n_i unused
        k = np.arange(n_layers)[None, None, :]
        blocks = (np.maximum(states, 1)[:, :, None] - 1 + k) // c  # (N, R, K): j = (m + k) // C
        self.key_table = self.hash.keys[k, np.arange(n_inputs)[:, None, None], blocks].reshape(-1, n_layers)
        centres = elements[:, None, None] - ((blocks + 0.5) * c - k)
        self.table = np.concatenate([centres.reshape(-1, n_layers), self.key_table.view(np.float64)], axis=1)
        self.offsets = np.arange(n_inputs) * float(stride)

    def reversed_coordinate(self, inputs: np.ndarray) -> np.ndarray:
        """y (n, N) of float inputs (n, N): (T - I) / dd clipped to the layout's range (the class docstring)."""
        y = (self.top - inputs) / self.widths
        return np.minimum(np.maximum(y, self.y_low), self.y_high)

    def table_rows(self, y: np.ndarray) -> np.ndarray:
        """(n, N) int rows of `table` and `key_table` for y (n, N), as the hot path computes them."""
        return (y + self.offsets).astype(np.intp)

    def consequent_inputs(self, y: np.ndarray) -> np.ndarray:
        """s (n, N + 1) = [1, s_1 .. s_N] of y (n, N), as the hot path computes it."""
        s = np.ones((len(y), y.shape[1] + 1))
        s[:, 1:] = y * self.s_scale + self.s_offset
        return s
