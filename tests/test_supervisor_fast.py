"""Supervisor.joints' float path (`_within_limits`) gives the straightforward clamp and step bound's answer."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from hil.run.config import load_bench
from hil.run.supervisor import SafetyStop, Supervisor

NAMES = ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")


def _pair(max_step: object = 0.015, lower: np.ndarray | None = None,
          upper: np.ndarray | None = None) -> tuple[Supervisor, Supervisor]:
    joints = load_bench().driver["joints"]
    lo = np.array([j["lower"] for j in joints]) if lower is None else lower
    hi = np.array([j["upper"] for j in joints]) if upper is None else upper
    fast = Supervisor(NAMES, lo.copy(), hi.copy(), max_step, load_bench().arm.dh, 0.01, 0.2)  # type: ignore[arg-type]
    plain = Supervisor(NAMES, lo.copy(), hi.copy(), max_step, load_bench().arm.dh, 0.01, 0.2)  # type: ignore[arg-type]
    plain._within_limits = lambda q_target, q_planned: None  # type: ignore[method-assign]
    return fast, plain


def _outcome(sup: Supervisor, q_target: object, q_planned: object) -> tuple[object, ...]:
    try:
        q, limited = sup.joints(q_target, q_planned)  # type: ignore[arg-type]
    except (SafetyStop, ValueError) as exc:
        return type(exc), str(exc)
    return q.tobytes(), q.dtype, q.shape, limited


def _check(fast: Supervisor, plain: Supervisor, q_target: object, q_planned: object) -> None:
    assert _outcome(fast, q_target, q_planned) == _outcome(plain, q_target, q_planned)


def test_seeded_targets_match_the_straightforward_path() -> None:
    rng = random.Random(11)
    fast, plain = _pair()
    lo, hi = fast.lower.tolist(), fast.upper.tolist()
    taken = 0
    for _ in range(3000):
        planned = np.array([rng.uniform(a, b) for a, b in zip(lo, hi, strict=True)])
        kind = rng.randrange(6)
        if kind == 0:  # a small step, inside
            target = planned + np.array([rng.uniform(-0.01, 0.01) for _ in lo])
        elif kind == 1:  # a long step, inside: bounded
            target = np.array([rng.uniform(a, b) for a, b in zip(lo, hi, strict=True)])
        elif kind == 2:  # on a limit, or a hair past it
            target = planned.copy()
            i = rng.randrange(len(lo))
            target[i] = rng.choice([lo[i], hi[i], lo[i] - 1e-9, hi[i] + 1e-9, lo[i] - 0.1, hi[i] + 0.1])
        elif kind == 3:  # not finite
            target = planned.copy()
            target[rng.randrange(len(lo))] = rng.choice([math.nan, math.inf, -math.inf])
        elif kind == 4:  # the same joints (no step), signed zeros
            target = planned.copy()
            target[rng.randrange(len(lo))] = rng.choice([0.0, -0.0])
        else:  # a planned vector that is not finite
            target = planned.copy()
            planned[rng.randrange(len(lo))] = math.nan
        _check(fast, plain, target, planned)
        taken += fast._within_limits(target, planned) is not None
    assert taken > 1000  # the float path decided most of them


def test_unusual_inputs_take_the_straightforward_path() -> None:
    fast, plain = _pair()
    q = np.zeros(5) + 0.1
    for target, planned in ((q.tolist(), q), (q, q.tolist()), (q.astype(np.float32), q), (q[:4], q), (q, q[:4]),
                            (q.reshape(1, 5), q), (np.zeros(5, dtype=int), q)):
        _check(fast, plain, target, planned)
    for step in (0.015, np.float64(0.015), math.inf, 0.0, -1.0, math.nan, np.array([0.01, 0.02, 0.03, 0.04, 0.05])):
        fast, plain = _pair(max_step=step)
        _check(fast, plain, q + 0.5, q)
        _check(fast, plain, q + 0.001, q)


@pytest.mark.parametrize("case", ["zero", "swapped", "nan", "short"])
def test_limits_without_the_float_path(case: str) -> None:
    lo, hi = np.full(5, -1.0), np.full(5, 1.0)
    if case == "zero":
        lo[2] = 0.0
    elif case == "swapped":
        lo[1], hi[1] = 1.0, -1.0
    elif case == "nan":
        hi[3] = math.nan
    else:
        lo, hi = lo[:4], hi[:4]
    fast, plain = _pair(lower=lo, upper=hi)
    for target in (np.full(5, 0.5), np.full(5, 0.0), np.full(5, -0.0), np.full(5, 0.9)):
        _check(fast, plain, target, np.full(5, 0.4))


def test_limits_changed_in_place_are_seen() -> None:
    fast, plain = _pair()
    q = np.full(5, 0.1)
    _check(fast, plain, q, q)
    for sup in (fast, plain):
        sup.upper[0] = 0.05
    _check(fast, plain, q, q)  # now outside: the joint-limits stop
    for sup in (fast, plain):
        sup.upper[0] = 0.0
    _check(fast, plain, np.full(5, -0.1), np.full(5, -0.1))
