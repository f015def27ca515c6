"""control.learning: the shared quantisation (eqs. 14-15, Figs. 5-6, the hash) and FCMAC-T-S (eqs. 16-24).

Hand-computed cases of Pan et al. 2018 section IV, then learning on servo-like data: feature
errors of 4 image points under a similarity motion, decaying along "IBVS lines" as in Fig. 17.
"""

from __future__ import annotations

import itertools
import tracemalloc

import numpy as np
import pytest

from control.learning import (
    MEMBERSHIP_FLOOR,
    Cmac,
    FcmacTs,
    HypercubeHash,
    InputLayout,
    active_blocks,
    active_memberships,
    block_span,
    element_indices,
    state_variables,
    triangular_membership,
)
from control.learning.quantisation import _splitmix64

FEATURES = tuple(f"e_{axis}_{shape}" for shape in ("triangle", "circle", "square", "cross") for axis in "uv")
JOINTS = tuple(f"joint_{i}" for i in range(1, 7))


# --- servo-like data ----------------------------------------------------------------------------------

_CORNERS = np.array([[-60.0, -60.0], [60.0, -60.0], [60.0, 60.0], [-60.0, 60.0]])


def feature_errors(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 8) pixel errors of 4 square corners moved by a random similarity (shift, turn, scale)."""
    shift = rng.uniform(-150.0, 150.0, (n, 1, 2))
    turn, scale = rng.uniform(-0.5, 0.5, n), rng.uniform(0.7, 1.3, n)
    c, s = scale * np.cos(turn), scale * np.sin(turn)
    rotation = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    moved = np.einsum("nij,pj->npi", rotation, _CORNERS) + shift
    return (moved - _CORNERS).reshape(n, 8)


def servo_lines(rng: np.random.Generator, lines: int, steps: int = 60, rate: float = 0.08) -> np.ndarray:
    """IBVS-like runs: each start error decays geometrically to 0 over `steps` control periods."""
    start = feature_errors(rng, lines)
    decay = (1.0 - rate) ** np.arange(steps)
    return (start[:, None, :] * decay[None, :, None]).reshape(-1, 8)


def joint_steps(errors: np.ndarray) -> np.ndarray:
    """A smooth, mildly nonlinear (feature error -> joint variation) map standing in for IBVS, rad per step."""
    a = np.random.default_rng(42).normal(size=(6, 8)) / np.sqrt(8.0)
    z = errors / 100.0
    return 0.05 * z @ a.T + 0.01 * np.tanh(z[:, :6])


# --- eq. 14 -------------------------------------------------------------------------------------------


def test_eq14_state_variable_hand_values() -> None:
    layout = InputLayout(("a", "b"), lower=(-2.0, 0.0), upper=(3.0, 100.0), element_width=(0.5, 10.0),
                         layers=2, block_elements=4)
    # a: S = ceil((I + 2) / 0.5); b: S = ceil(I / 10); both clipped to their range first
    inputs = np.array([[-2.0, 0.0],     # V_L: S = 0
                       [-1.9, 37.0],    # ceil(0.2) = 1, ceil(3.7) = 4
                       [-1.5, 40.0],    # ceil(1.0) = 1 (an element holds its upper end), ceil(4.0) = 4
                       [-1.49, 40.5],   # ceil(1.02) = 2, ceil(4.05) = 5
                       [0.0, 99.9],     # ceil(4.0) = 4, ceil(9.99) = 10
                       [7.0, -5.0]])    # clipped to 3.0 -> ceil(10) = 10, clipped to 0 -> 0
    expected = np.array([[0, 0], [1, 4], [1, 4], [2, 5], [4, 10], [10, 0]])
    np.testing.assert_array_equal(state_variables(layout, inputs), expected)
    np.testing.assert_array_equal(layout.elements, [10, 10])
    # the 0-based element: V_L joins the first element
    np.testing.assert_array_equal(element_indices(layout, inputs), np.maximum(expected, 1) - 1)


# --- Fig. 5: K = 3, C = 5 on one input ------------------------------------------------------------------

FIG5 = InputLayout(("v",), lower=0.0, upper=20.0, element_width=1.0, layers=3, block_elements=5)


def test_fig5_block_spans() -> None:
    # layer k's block j spans [5 j - k, 5 j - k + 5] (dd = 1): each layer shifted by one element
    spans = {k: [tuple(float(x[0]) for x in block_span(FIG5, k, j)) for j in range(5)] for k in range(3)}
    assert spans[0][:4] == [(0, 5), (5, 10), (10, 15), (15, 20)]
    assert spans[1] == [(-1, 4), (4, 9), (9, 14), (14, 19), (19, 24)]
    assert spans[2] == [(-2, 3), (3, 8), (8, 13), (13, 18), (18, 23)]
    np.testing.assert_array_equal(FIG5.blocks_per_layer[:, 0], [4, 5, 5])


def test_fig5_each_element_lies_in_one_block_per_layer() -> None:
    centres = np.arange(20) + 0.5  # the middle of each element
    blocks = active_blocks(FIG5, centres[:, None])[:, :, 0]  # (20, K)
    for k in range(3):
        a, b = block_span(FIG5, k, blocks[:, k])
        assert np.all((a <= centres) & (centres <= b))
        inside = [(block_span(FIG5, k, j)[0][0] <= c <= block_span(FIG5, k, j)[1][0]) for c in centres
                  for j in range(5)]
        assert sum(inside) == 20  # exactly one block of layer k per element
    # element 6 (6, 7]: blocks 1, 1, 1 = elements [5, 10), [4, 9), [3, 8): adjacent layers share C - 1 = 4
    np.testing.assert_array_equal(blocks[6], [1, 1, 1])


@pytest.mark.parametrize(("value", "blocks", "grades"), [
    # v = 6.5: [5, 10] centre 7.5 -> 1 - 1/2.5 = 0.6; [4, 9] centre 6.5 -> 1; [3, 8] centre 5.5 -> 0.6
    (6.5, [1, 1, 1], [0.6, 1.0, 0.6]),
    # v = 5 is the upper end of element 5: [0, 5] edge -> 0; [4, 9] -> 1 - 1.5/2.5 = 0.4; [3, 8] -> 1 - 0.5/2.5 = 0.8
    (5.0, [0, 1, 1], [0.0, 0.4, 0.8]),
    # v = V_L = 0: [0, 5] edge -> 0; [-1, 4] centre 1.5 -> 0.4; [-2, 3] centre 0.5 -> 0.8
    (0.0, [0, 0, 0], [0.0, 0.4, 0.8]),
    # v = 12.2: [10, 15] -> 1 - 0.3/2.5 = 0.88; [9, 14] -> 1 - 0.7/2.5 = 0.72; [8, 13] -> 1 - 1.7/2.5 = 0.32
    (12.2, [2, 2, 2], [0.88, 0.72, 0.32]),
])
def test_fig5_active_blocks_and_memberships(value: float, blocks: list[int], grades: list[float]) -> None:
    np.testing.assert_array_equal(active_blocks(FIG5, [value])[:, 0], blocks)
    np.testing.assert_allclose(active_memberships(FIG5, [value])[:, 0], grades, atol=1e-12)


def test_fig5_memberships_never_all_vanish() -> None:
    values = np.linspace(0.0, 20.0, 2001)[:, None]  # every element edge included
    grades = active_memberships(FIG5, values)[:, :, 0]
    assert np.all((grades == 0.0).sum(axis=1) <= 1)  # K <= C: an input is on a block edge on one layer at most
    assert grades.sum(axis=1).min() > 0.5


def test_eq15_triangle() -> None:
    values = [4.0, 2.0, 6.0, 3.0, 5.5, 1.0, 7.0]
    np.testing.assert_allclose(triangular_membership(values, 2.0, 6.0), [1.0, 0.0, 0.0, 0.5, 0.25, 0.0, 0.0])


# --- Fig. 6: two inputs, K = 3, C = 3 -----------------------------------------------------------------------

FIG6 = InputLayout(("e_u", "e_v"), lower=0.0, upper=9.0, element_width=1.0, layers=3, block_elements=3)


def test_fig6_hypercube_per_layer_and_activation() -> None:
    e = np.array([4.5, 7.2])  # S = (5, 8), elements (4, 7)
    # layer 0: blocks (4 // 3, 7 // 3) = (1, 2); layer 1: (5 // 3, 8 // 3) = (1, 2); layer 2: (2, 3)
    np.testing.assert_array_equal(active_blocks(FIG6, e), [[1, 2], [1, 2], [2, 3]])
    # layer 0: [3, 6] c 4.5 -> 1, [6, 9] c 7.5 -> 0.8; layer 1: [2, 5] c 3.5 -> 1/3, [5, 8] c 6.5 -> 8/15;
    # layer 2: [4, 7] c 5.5 -> 1/3, [7, 10] c 8.5 -> 2/15. A_l = product of the two (eq. 17)
    grades = active_memberships(FIG6, e)
    np.testing.assert_allclose(grades, [[1.0, 0.8], [1 / 3, 8 / 15], [1 / 3, 2 / 15]])
    rules = FcmacTs(FIG6, ("q",), memory=1024).rules(e)
    np.testing.assert_allclose(rules.activation, [0.8, 8 / 45, 2 / 45], rtol=1e-7)  # + floor 1e-9 each
    np.testing.assert_allclose(rules.activation, np.prod(grades + MEMBERSHIP_FLOOR, axis=1), rtol=1e-12)


def test_fig6_nearby_inputs_share_some_hypercubes() -> None:
    model = FcmacTs(FIG6, ("q",), memory=1024)
    a, b = np.array([4.5, 7.2]), np.array([4.5, 8.2])  # e_v moves from element 7 to 8
    # blocks of b: (1, 2), (1, 3), (2, 3): the same hypercube on layers 0 and 2, a new one on layer 1
    np.testing.assert_array_equal(active_blocks(FIG6, b), [[1, 2], [1, 3], [2, 3]])
    same = model.rules(a).rows == model.rules(b).rows
    np.testing.assert_array_equal(same, [True, False, True])


def test_hash_is_fixed_and_seeded() -> None:
    assert int(_splitmix64(np.array([0], dtype=np.uint64))[0]) == 0xE220A8397B1DCDAF  # SplitMix64's test vector
    blocks = np.array([[1, 2], [1, 2], [2, 3]])
    rows = HypercubeHash(FIG6, 1024, 0).rows(blocks)
    np.testing.assert_array_equal(rows, [96, 1024 + 277, 2048 + 770])  # layer l's rows start at l * memory
    np.testing.assert_array_equal(HypercubeHash(FIG6, 1024, 0).rows(blocks), rows)
    assert not np.array_equal(HypercubeHash(FIG6, 1024, 7).rows(blocks), rows)


def test_model_rows_match_the_hash_of_active_blocks() -> None:
    layout = InputLayout(FEATURES, -320.0, 320.0)
    model = FcmacTs(layout, JOINTS, memory=512, seed=3)
    errors = feature_errors(np.random.default_rng(1), 200)
    expected = HypercubeHash(layout, 512, 3).rows(active_blocks(layout, errors)) - np.arange(8) * 512
    rows = np.array([model.rules(e).rows for e in errors])
    np.testing.assert_array_equal(rows, expected)


# --- eqs. 19-20 and 24 ----------------------------------------------------------------------------------------


def test_eq19_20_hand_case() -> None:
    model = FcmacTs(FIG6, ("q",), memory=1024)
    e = np.array([4.5, 7.2])
    rules = model.rules(e)
    # A = (0.8, 8/45, 2/45), sum 46/45: Phi = (18, 4, 1) / 23; s_i = 2 I_i / 9 - 1: s = [1, 0, 0.6]
    np.testing.assert_allclose(rules.phi, np.array([18, 4, 1]) / 23, rtol=1e-7)
    np.testing.assert_allclose(rules.s, [1.0, 0.0, 0.6], atol=1e-15)
    p = model.parameters
    p[0, rules.rows[0], :, 0] = [1.0, 0.0, 0.0]  # w_0 = 1
    p[1, rules.rows[1], :, 0] = [2.0, 0.0, 0.0]  # w_1 = 2
    p[2, rules.rows[2], :, 0] = [0.0, 0.0, 10.0]  # w_2 = 10 * 0.6 = 6
    # Theta = (18 * 1 + 4 * 2 + 1 * 6) / 23 = 32 / 23
    np.testing.assert_allclose(model.predict(e), [32 / 23], rtol=1e-7)
    np.testing.assert_allclose(model.predict_batch(e[None]), [[32 / 23]], rtol=1e-7)


def test_eq24_update_changes_only_the_active_rules_by_the_gradient() -> None:
    model = FcmacTs(FIG6, ("q1", "q2"), memory=64, learning_rate=0.3)
    model.set_parameters(np.random.default_rng(0).normal(size=model.parameters.shape))
    e, theta_d = np.array([4.5, 7.2]), np.array([0.5, -1.0])
    before = model.parameters.copy()
    theta = model.predict(e).copy()
    rules = model.rules(e)
    gamma = model.update(e, theta_d)
    np.testing.assert_allclose(gamma, theta_d - theta, rtol=1e-12)
    after = model.parameters
    changed = np.zeros(after.shape[:2], dtype=bool)
    for layer, row in enumerate(rules.rows):
        expected = 0.3 * rules.phi[layer] * np.outer(rules.s, gamma)  # eta * gamma * Phi_l * s
        np.testing.assert_allclose(after[layer, row] - before[layer, row], expected, rtol=1e-10, atol=1e-15)
        changed[layer, row] = True
    np.testing.assert_array_equal(after[~changed], before[~changed])
    # the step is a gradient step: the error on that sample shrinks
    assert np.all(np.abs(theta_d - model.predict(e)) < np.abs(gamma))


def test_fit_is_the_per_sample_rule() -> None:
    layout = InputLayout(FEATURES, -320.0, 320.0)
    errors = servo_lines(np.random.default_rng(2), 2, steps=20)
    targets = joint_steps(errors)
    fitted, stepped = FcmacTs(layout, JOINTS, memory=256), FcmacTs(layout, JOINTS, memory=256)
    seen: list[tuple[int, float]] = []
    history = fitted.fit(errors, targets, epochs=2, shuffle_seed=None, progress=lambda k, rms: seen.append((k, rms)))
    for _ in range(2):
        for e, t in zip(errors, targets, strict=True):
            stepped.update(e, t)
    np.testing.assert_allclose(fitted.parameters, stepped.parameters, rtol=1e-12, atol=1e-15)
    assert seen == list(enumerate(history, start=1))
    rms = np.sqrt(np.mean((fitted.predict_batch(errors) - targets) ** 2))
    assert history[-1] == pytest.approx(rms, rel=1e-9)
    assert fitted.training == {"samples": 40, "epochs": 2, "final_rms": history[-1]}


# --- learning -----------------------------------------------------------------------------------------------


def test_fcmac_ts_fits_servo_lines_and_generalises_better_than_cmac() -> None:
    """Fig. 17's protocol (training runs, then new start points) with the same K, C, memory and epochs.

    24 training lines rather than the paper's 8: with 8, most new start points fall in hypercubes
    no run visited and both models are poor there (0.8-0.9 of the std), which tests nothing.
    """
    rng = np.random.default_rng(7)
    train, new = servo_lines(rng, 24, steps=30, rate=0.15), servo_lines(rng, 6, steps=30, rate=0.15)
    train_targets, new_targets = joint_steps(train), joint_steps(new)
    scale = train_targets.std()
    layout = InputLayout(FEATURES, -320.0, 320.0)  # defaults: dd = 10 px, K = 8, C = 16
    fcmac, cmac = FcmacTs(layout, JOINTS), Cmac(layout, JOINTS)  # memory 4096, eta 0.2 and 0.5
    history = fcmac.fit(train, train_targets, epochs=60)
    cmac.fit(train, train_targets, epochs=60)
    assert history[9] < 0.3 * scale and history[-1] < 0.12 * scale  # measured: 0.23 and 0.09 of the std
    assert all(later <= earlier * 1.02 for earlier, later in itertools.pairwise(history))

    def held_out(model: FcmacTs | Cmac) -> float:
        return float(np.sqrt(np.mean((model.predict_batch(new) - new_targets) ** 2)))

    assert held_out(fcmac) < 0.75 * held_out(cmac)  # measured: 0.38 vs 0.68 of the std


# --- the hot path ---------------------------------------------------------------------------------------------


@pytest.fixture
def trained() -> FcmacTs:
    layout = InputLayout(FEATURES, -320.0, 320.0)
    model = FcmacTs(layout, JOINTS, memory=1024)
    errors = servo_lines(np.random.default_rng(3), 4, steps=30)
    model.fit(errors, joint_steps(errors), epochs=3)
    return model


def test_predict_matches_predict_batch_row_by_row(trained: FcmacTs) -> None:
    errors = np.concatenate([feature_errors(np.random.default_rng(4), 300),
                             [[400.0] * 8, [-400.0] * 8, [-320.0] * 8, [320.0] * 8]])  # clipped, edges
    batch = trained.predict_batch(errors)
    for e, row in zip(errors, batch, strict=True):
        np.testing.assert_allclose(trained.predict(e), row, rtol=1e-12, atol=1e-15)
    assert np.abs(batch).max() > 0.0


def test_predict_reuses_its_buffer_and_allocates_nothing(trained: FcmacTs) -> None:
    e = feature_errors(np.random.default_rng(5), 1)[0]
    first = trained.predict(e)
    assert trained.predict(e + 1.0) is first  # the model's output buffer, overwritten per call
    mine = np.empty(6)
    assert trained.predict(e, out=mine) is mine
    np.testing.assert_allclose(mine, trained.predict_batch(e[None])[0], rtol=1e-12, atol=1e-15)
    trained.predict(e)
    current, peak = predict_memory(trained, e)
    assert current < 256  # no growth over 1000 calls
    # no array is made: the only transient memory is numpy's iterator scratch in the broadcast and
    # reduction calls (~2.3 KB); one gather of the K rules' p_l alone would be K (N + 1) (M + 1) 8 = 4 KB
    assert peak < 4000


def test_predict_nan_gives_nan(trained: FcmacTs) -> None:
    e = np.zeros(8)
    e[2] = np.nan
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(trained.predict(e)))


# --- argument checks -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"names": ()}, "names"),
    ({"names": ("a", "a")}, "names"),
    ({"lower": (0.0, 1.0, 2.0)}, "lower"),
    ({"upper": -5.0}, "upper"),
    ({"upper": float("inf")}, "upper"),
    ({"element_width": 0.0}, "element_width"),
    ({"layers": 0}, "layers"),
    ({"layers": 6, "block_elements": 5}, "layers"),
    ({"block_elements": 2.5}, "block_elements"),
])
def test_layout_errors_name_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"names": ("a", "b"), "lower": 0.0, "upper": 10.0, "element_width": 1.0,
                               "layers": 3, "block_elements": 5}
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^InputLayout.{field}: ") as error:
        InputLayout(**args)  # type: ignore[arg-type]
    assert "\n" not in str(error.value)


def test_model_argument_errors() -> None:
    with pytest.raises(ValueError, match="memory: rows per layer must be a power of two"):
        FcmacTs(FIG6, ("q",), memory=1000)
    with pytest.raises(ValueError, match="learning_rate"):
        FcmacTs(FIG6, ("q",), learning_rate=0.0)
    with pytest.raises(ValueError, match="outputs"):
        FcmacTs(FIG6, ("q", "q"))
    model = FcmacTs(FIG6, ("q",), memory=16)
    with pytest.raises(ValueError, match=r"inputs: expected shape \(n, 2\)"):
        model.predict_batch(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="inputs: 1 values are NaN or inf"):
        model.fit([[0.0, np.nan]], [[0.0]])
    with pytest.raises(ValueError, match="targets: expected shape"):
        model.fit([[0.0, 1.0]], [[0.0, 1.0]])
    with pytest.raises(ValueError, match="inputs: expected one vector"):
        model.update([[0.0, 1.0]], [0.0])


def predict_memory(model: object, e: np.ndarray, calls: int = 1000) -> tuple[int, int]:
    """Bytes traced after `calls` predictions of `e`, and the peak during them, above the start."""
    model.predict(e)  # type: ignore[attr-defined]
    tracemalloc.start()
    try:
        model.predict(e)  # type: ignore[attr-defined]
        tracemalloc.reset_peak()
        start = tracemalloc.get_traced_memory()[0]
        for _ in range(calls):
            model.predict(e)  # type: ignore[attr-defined]
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return current - start, peak - start
