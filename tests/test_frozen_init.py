"""fast_frozen_init builds the instance the dataclass-generated __init__ builds (control/frozen_init.py)."""

from __future__ import annotations

import dataclasses
import inspect
import math
import random

import numpy as np
import pytest

from control.controllers.interface import ControllerInput, ControllerOutput, Event, Internal
from control.frozen_init import fast_frozen_init
from control.kinematics import IKResult, ToolPose
from control.reactive_laws import DesiredPose, ReactiveStep
from control.task import LawStep, TaskCommand, TaskInternals, TaskObservation, TaskState, Transition

DECORATED = (ToolPose, IKResult, DesiredPose, ReactiveStep, TaskObservation, Transition, TaskInternals, TaskCommand,
             LawStep, Internal, Event, ControllerOutput, ControllerInput)


def _straightforward(cls: type, *args: object, **kwargs: object) -> object:
    """What the generated frozen __init__ does: bind, each field by object.__setattr__, then __post_init__."""
    bound = inspect.signature(cls.__init__).bind(None, *args, **kwargs)
    bound.apply_defaults()
    obj = object.__new__(cls)
    for f in dataclasses.fields(cls):
        value = bound.arguments[f.name]
        if value is dataclasses.MISSING:
            value = f.default_factory()  # type: ignore[misc]
        object.__setattr__(obj, f.name, value)
    if hasattr(cls, "__post_init__"):
        obj.__post_init__()
    return obj


def _same(a: object, b: object) -> None:
    assert type(a) is type(b)
    assert list(vars(a)) == list(vars(b))
    for key in vars(a):
        x, y = vars(a)[key], vars(b)[key]
        if isinstance(x, np.ndarray):
            assert x.tobytes() == y.tobytes() and x.dtype == y.dtype and x.flags.writeable == y.flags.writeable
        else:
            assert repr(x) == repr(y)
    assert repr(a) == repr(b)


@pytest.mark.parametrize("cls", DECORATED, ids=lambda c: c.__name__)
def test_signature_is_the_fields(cls: type) -> None:
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    fields = dataclasses.fields(cls)
    assert [p.name for p in params] == [f.name for f in fields]
    for p, f in zip(params, fields, strict=True):
        if f.default is not dataclasses.MISSING:
            assert p.default is f.default
        elif f.default_factory is dataclasses.MISSING:
            assert p.default is inspect.Parameter.empty


def test_still_frozen() -> None:
    pose = ToolPose(0.1, 0.2, 0.3, 0.4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.x = 1.0  # type: ignore[misc]


def test_generic_class_with_defaults_factory_and_post_init() -> None:
    calls: list[int] = []

    @dataclasses.dataclass(frozen=True)
    class Plain:
        a: float
        b: list[int] = dataclasses.field(default_factory=list)
        c: str = "c"

        def __post_init__(self) -> None:
            calls.append(1)
            object.__setattr__(self, "a", float(self.a))

    Fast = fast_frozen_init(dataclasses.make_dataclass(
        "Plain", [("a", float), ("b", list, dataclasses.field(default_factory=list)), ("c", str, "c")],
        frozen=True, namespace={"__post_init__": Plain.__post_init__}))
    for args, kwargs in (((1,), {}), ((2, [3]), {}), ((), {"a": 4, "c": "x"}), ((5,), {"b": [1, 2]})):
        x, y = Plain(*args, **kwargs), Fast(*args, **kwargs)
        assert vars(x) == vars(y) and list(vars(x)) == list(vars(y))
    assert Fast(1).b is not Fast(1).b  # a fresh default each time
    assert len(calls) == 10  # 4 + 4 compared, 2 for the fresh default


def test_refuses_what_it_does_not_handle() -> None:
    @dataclasses.dataclass
    class Mutable:
        a: float

    @dataclasses.dataclass(frozen=True)
    class Hidden:
        a: float
        b: float = dataclasses.field(init=False, default=0.0)

    for cls in (Mutable, Hidden, int):
        with pytest.raises(TypeError):
            fast_frozen_init(cls)


def test_seeded_records_match_the_generated_init() -> None:
    rng = random.Random(7)
    for _ in range(200):
        f = [rng.uniform(-2.0, 2.0) for _ in range(8)]
        arr = np.array(f[:3])
        desired = DesiredPose(*f[:4])
        cases: list[tuple[type, tuple[object, ...], dict[str, object]]] = [
            (ToolPose, tuple(f[:4]), {}),
            (ToolPose, tuple(f[:5]), {}),
            (IKResult, (True, arr, ""), {"residual": f[5]}),
            (DesiredPose, tuple(f[:4]), {"pitch": f[4]}),
            (ReactiveStep, ("pbvs", list(f[:3]), f[3], f[4], f[5], arr, f[6], desired), {}),
            (TaskObservation, (list(f[:3]), f[3], rng.random() < 0.5, [f[4] * 100, f[5] * 100],
                               rng.choice([None, f[6], math.nan]), False, rng.random() < 0.5), {}),
            (TaskObservation, (arr, f[3], True, None, None, True, False), {"stationary_periods": rng.randrange(9)}),
            (Transition, (rng.randrange(99), TaskState.GRIP, TaskState.LIFT, "why"), {}),
            (TaskInternals, (TaskState.LIFT, "pbvs", None, arr, f[0], 1, 2, 0, True), {}),
            (LawStep, ("pbvs", None, desired, arr, f[1]), {"finished": True, "status": "s"}),
            (TaskCommand, (desired, "hold", TaskState.LIFT, None), {}),
            (Internal, ("g", ("a", "b"), (f[0], f[1])), {}),
            (Event, ("INFO", "m"), {}),
            (ControllerOutput, ("open", "running", "LIFT"), {"pose": ToolPose(*f[:4]), "internals": ()}),
            (ControllerOutput, ("open", "done", "DONE"), {}),
            (ControllerInput, (rng.randrange(99), f[0], 0.02, arr, arr * 0.0, arr, f[1]), {}),
            (ControllerInput, (1, f[0], 0.02, arr, arr, arr, None), {"detections": (), "features": arr}),
        ]
        for cls, args, kwargs in cases:
            _same(cls(*args, **kwargs), _straightforward(cls, *args, **kwargs))


def test_post_init_errors_are_the_same() -> None:
    with pytest.raises(ValueError, match="exactly one of pose and joints"):
        ControllerOutput("open", "running", "LIFT")
    with pytest.raises(ValueError, match="x_e must be finite"):
        TaskObservation([0.0, math.inf, 0.0], 0.0, True, None, None, False, False)


@pytest.mark.parametrize("cls", [TaskObservation, ReactiveStep], ids=lambda c: c.__name__)
def test_post_init_dict_writes_are_object_setattr(cls: type) -> None:
    """Their __post_init__ writes fields into __dict__: what object.__setattr__ does for a name that no data
    descriptor on the class takes over."""
    for f in dataclasses.fields(cls):
        attr = inspect.getattr_static(cls, f.name, None)
        assert not hasattr(type(attr), "__set__"), f.name


def test_frozen_arrays_stay_read_only() -> None:
    obs = TaskObservation([0.1, 0.2, 0.3], 0.0, True, [1.0, 2.0], None, False, False)
    step = ReactiveStep("pbvs", [0.1, 0.2, 0.3], 0.3, 0.1, 0.0, [0.0, 0.1, 0.2], 0.0, DesiredPose(0.1, 0.2, 0.3, 0.0))
    for arr in (obs.x_e, obs.object_pixel, step.position_error, step.velocity):
        assert isinstance(arr, np.ndarray) and not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0] = 1.0


def test_a_dataclasses_module_laid_out_otherwise_keeps_the_generated_init(monkeypatch: pytest.MonkeyPatch) -> None:
    @dataclasses.dataclass(frozen=True)
    class Point:
        x: float
        y: float = 0.0

    generated = Point.__init__
    monkeypatch.delattr(dataclasses, "_FIELD")  # a future Python's dataclasses, say
    assert fast_frozen_init(Point) is Point and Point.__init__ is generated
    assert Point(1.0) == Point(1.0, 0.0)
