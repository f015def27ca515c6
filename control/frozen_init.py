"""A faster `__init__` for the frozen dataclasses a control period builds by the dozen.

A frozen dataclass's generated `__init__` stores every field through `object.__setattr__` (it has to
get past the class's own `__setattr__`, which raises): about 0.1 us a field. A control period builds
some ten such records (the tool pose, the observation, the reactive step, the law's step, the
internals, the command, the controller's output), some 80 fields. `fast_frozen_init` gives a class
an `__init__` with the same signature that writes the fields straight into the instance's
`__dict__`, as pickle does when it rebuilds one, then calls `__post_init__` as the generated one
would: the same instance (the same `__dict__`, in field order), still frozen, at a third of the cost.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

__all__ = ["fast_frozen_init"]

C = TypeVar("C", bound=type)


def fast_frozen_init(cls: C) -> C:
    """`cls` (a frozen dataclass without `__slots__`, InitVar or init=False fields) with an `__init__`
    that stores its fields in the instance `__dict__` directly; signature, defaults, default
    factories and the `__post_init__` call are the generated `__init__`'s."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen:
        raise TypeError(f"fast_frozen_init: {cls.__name__} is not a frozen dataclass")
    if "__slots__" in cls.__dict__:
        raise TypeError(f"fast_frozen_init: {cls.__name__} has __slots__ (no instance __dict__)")
    fields = list(cls.__dict__["__dataclass_fields__"].values())
    plain = getattr(dataclasses, "_FIELD", None)  # how dataclasses marks a plain field (not ClassVar, InitVar)
    if plain is None or any(not hasattr(f, "_field_type") for f in fields):
        return cls  # a dataclasses module laid out otherwise: the generated __init__ stays (correct, slower)
    if any(f._field_type is not plain or not f.init or f.kw_only for f in fields):
        raise TypeError(f"fast_frozen_init: {cls.__name__} has an InitVar, init=False or keyword-only field")
    namespace: dict[str, Any] = {"_MISSING": dataclasses.MISSING}
    args, body = ["self"], ["_d = self.__dict__"]
    for f in fields:
        if f.default is not dataclasses.MISSING:
            namespace[f"_dflt_{f.name}"] = f.default
            args.append(f"{f.name}=_dflt_{f.name}")
            body.append(f"_d[{f.name!r}] = {f.name}")
        elif f.default_factory is not dataclasses.MISSING:
            namespace[f"_fact_{f.name}"] = f.default_factory
            args.append(f"{f.name}=_MISSING")
            body.append(f"_d[{f.name!r}] = _fact_{f.name}() if {f.name} is _MISSING else {f.name}")
        else:
            args.append(f.name)
            body.append(f"_d[{f.name!r}] = {f.name}")
    if hasattr(cls, "__post_init__"):
        body.append("self.__post_init__()")
    source = f"def __init__({', '.join(args)}):\n" + "".join(f"    {line}\n" for line in body)
    exec(source, namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    init.__annotations__ = dict(cls.__init__.__annotations__)
    cls.__init__ = init  # type: ignore[misc]
    return cls
