"""control.learning.cmac: Albus's CMAC, the baseline - rectangular fields, sum of K weights, the LMS rule."""

from __future__ import annotations

import numpy as np
import pytest

from control.learning import Cmac, FcmacTs, HypercubeHash, InputLayout, active_blocks
from tests.test_fcmac_ts import FEATURES, FIG6, JOINTS, feature_errors, joint_steps, predict_memory, servo_lines


def test_output_is_the_sum_of_the_active_weights() -> None:
    model = Cmac(FIG6, ("q1", "q2"), memory=64)
    e = np.array([4.5, 7.2])
    rows = model.active_rows(e)
    for layer, row in enumerate(rows):
        model.parameters[layer, row] = [10.0 ** layer, -1.0]
    np.testing.assert_allclose(model.predict(e), [111.0, -3.0])
    np.testing.assert_allclose(model.predict_batch(e[None]), [[111.0, -3.0]])


def test_receptive_fields_are_rectangular() -> None:
    model = Cmac(FIG6, ("q",), memory=64)
    model.set_parameters(np.random.default_rng(0).normal(size=model.parameters.shape))
    # (4.1, 6.1) and (4.9, 6.9) lie in the same elements (5, 7), so in the same blocks of every layer:
    # membership 1 in each, the same output; a triangular field would weigh them differently
    a, b = np.array([4.1, 6.1]), np.array([4.9, 6.9])
    np.testing.assert_array_equal(active_blocks(FIG6, a), active_blocks(FIG6, b))
    assert model.predict(a)[0] == model.predict(b)[0]


def test_rows_are_the_shared_hash_of_the_active_blocks() -> None:
    layout = InputLayout(FEATURES, -320.0, 320.0)
    errors = feature_errors(np.random.default_rng(1), 100)
    cmac, fcmac = Cmac(layout, JOINTS, memory=512, seed=5), FcmacTs(layout, JOINTS, memory=512, seed=5)
    expected = HypercubeHash(layout, 512, 5).rows(active_blocks(layout, errors)) - np.arange(8) * 512
    np.testing.assert_array_equal([cmac.active_rows(e) for e in errors], expected)
    np.testing.assert_array_equal([fcmac.rules(e).rows for e in errors], expected)


def test_update_is_the_lms_rule_on_the_active_weights_only() -> None:
    model = Cmac(FIG6, ("q1", "q2"), memory=64, learning_rate=0.5)
    model.set_parameters(np.random.default_rng(2).normal(size=model.parameters.shape))
    e, theta_d = np.array([4.5, 7.2]), np.array([1.0, -2.0])
    before = model.parameters.copy()
    theta = model.predict(e).copy()
    gamma = model.update(e, theta_d)
    np.testing.assert_allclose(gamma, theta_d - theta)
    rows = model.active_rows(e)
    changed = np.zeros(before.shape[:2], dtype=bool)
    changed[np.arange(3), rows] = True
    np.testing.assert_allclose(model.parameters[changed] - before[changed], np.tile(0.5 / 3 * gamma, (3, 1)))
    np.testing.assert_array_equal(model.parameters[~changed], before[~changed])
    np.testing.assert_allclose(theta_d - model.predict(e), 0.5 * gamma)  # the output moved by eta * gamma


def test_fit_is_the_per_sample_rule() -> None:
    layout = InputLayout(FEATURES, -320.0, 320.0)
    errors = servo_lines(np.random.default_rng(3), 2, steps=20)
    targets = joint_steps(errors)
    fitted, stepped = Cmac(layout, JOINTS, memory=256), Cmac(layout, JOINTS, memory=256)
    history = fitted.fit(errors, targets, epochs=2, shuffle_seed=None)
    for _ in range(2):
        for e, t in zip(errors, targets, strict=True):
            stepped.update(e, t)
    np.testing.assert_allclose(fitted.parameters, stepped.parameters, rtol=1e-12, atol=1e-15)
    assert history[-1] == pytest.approx(float(np.sqrt(np.mean((fitted.predict_batch(errors) - targets) ** 2))))
    assert fitted.training == {"samples": 40, "epochs": 2, "final_rms": history[-1]}


def test_reaches_a_small_training_error_on_its_training_points() -> None:
    """Fine quantisation (dd = 4 px, K = C = 8, 32 px fields): CMAC memorises 1000 points in 20 epochs."""
    errors = feature_errors(np.random.default_rng(11), 1000)
    targets = joint_steps(errors)
    model = Cmac(InputLayout(FEATURES, -320.0, 320.0, element_width=4.0, layers=8, block_elements=8), JOINTS)
    history = model.fit(errors, targets, epochs=20)
    scale = targets.std()
    assert history[9] < 0.01 * scale and history[-1] < 0.002 * scale  # measured: 0.0035 and 0.0002


@pytest.fixture
def trained() -> Cmac:
    model = Cmac(InputLayout(FEATURES, -320.0, 320.0), JOINTS, memory=1024)
    errors = servo_lines(np.random.default_rng(4), 4, steps=30)
    model.fit(errors, joint_steps(errors), epochs=3)
    return model


def test_predict_matches_predict_batch_row_by_row(trained: Cmac) -> None:
    errors = np.concatenate([feature_errors(np.random.default_rng(5), 300), [[400.0] * 8, [-400.0] * 8]])
    batch = trained.predict_batch(errors)
    for e, row in zip(errors, batch, strict=True):
        np.testing.assert_allclose(trained.predict(e), row, rtol=1e-12, atol=1e-15)
    assert np.abs(batch).max() > 0.0


def test_predict_reuses_its_buffer_and_allocates_nothing(trained: Cmac) -> None:
    e = feature_errors(np.random.default_rng(6), 1)[0]
    first = trained.predict(e)
    assert trained.predict(e + 1.0) is first
    mine = np.empty(6)
    assert trained.predict(e, out=mine) is mine
    current, peak = predict_memory(trained, e)
    assert current < 256  # no growth over 1000 calls
    assert peak < 2000  # numpy's iterator scratch in the reductions only (~0.9 KB), no array


def test_predict_nan_gives_nan(trained: Cmac) -> None:
    e = np.zeros(8)
    e[5] = np.nan
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(trained.predict(e)))
