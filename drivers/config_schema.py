"""The schema layer of every configuration file: strict pydantic models, and their errors as one line.

Models derive from `Schema`: strict types (a bool is not a number, a string not an integer; an int
is accepted where a float is expected), unknown keys refused, NaN and infinities refused. A
cross-field rule that blames one key raises `bad_value(...)`; `error_line` turns the first error
of a `ValidationError` into the line the bench prints:

    <where>: <dotted.key>: expected <what>, got <value!r>

Here in drivers/ so that drivers/ and hil/ share it; sim_backends/ may not import drivers/ and has
its own reduced twin (sim_backends/config_schema.py).
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Annotated, Any, get_args

from pydantic import BaseModel, ConfigDict, PlainValidator, Strict, ValidationError
from pydantic_core import PydanticCustomError

Pair = Annotated[tuple[float, float], Strict(False)]
"""Two numbers, written as a TOML array (strict items; a list is accepted for the tuple)."""


def _gear_ratio(value: Any) -> Fraction:
    pair = isinstance(value, list) and len(value) == 2 and all(type(v) is int for v in value) and value[1] != 0
    number = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not (pair or number):
        raise ValueError("a positive number or [num, den]")
    gear = Fraction(value[0], value[1]) if pair else Fraction(value).limit_denominator(1000)
    if gear <= 0:
        raise ValueError("a positive gear ratio")
    return gear


GearRatio = Annotated[Fraction, PlainValidator(_gear_ratio)]
"""A positive gear ratio (motor turns per joint turn): a number (to a fraction of denominator <= 1000) or
[num, den] (exact); the default of a field of this type must be a Fraction."""


class Schema(BaseModel):
    """Base of every configuration model: strict, closed (unknown keys refused), finite numbers, frozen."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)


def bad_value(expected: str, value: Any, *key: str | int) -> PydanticCustomError:
    """The error of a cross-field rule: `key` (relative to the validated model) should be `expected`, is `value`."""
    return PydanticCustomError("bad_value", "{expected}", {"expected": expected, "key": key, "value": value})


_WHAT = {
    "int_type": "an integer", "float_type": "a number", "string_type": "a string", "bool_type": "true or false",
    "list_type": "a list", "tuple_type": "a list", "model_type": "a table", "dict_type": "a table",
    "finite_number": "a finite number", "missing": "a value (the key is required)",
}
_BOUNDS = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}


def error_line(exc: ValidationError, where: str = "", model: type[BaseModel] | None = None,
               prefix: str = "") -> str:
    """The first error of `exc` as one line: `<where>: <prefix.dotted.key>: expected <what>, got <value!r>`.

    `model` (the validated model) lets an unknown key list the known ones.
    """
    err = exc.errors(include_url=False)[0]
    kind, loc, ctx = err["type"], tuple(err["loc"]), err.get("ctx") or {}
    got, what = repr(err["input"]), _expected(kind, ctx, err["msg"])
    if kind == "bad_value":
        loc, got = loc + tuple(ctx["key"]), repr(ctx["value"])
    elif kind == "missing" and loc and isinstance(loc[-1], int):  # a fixed-length array one item short
        loc, what = loc[:-1], f"a list of at least {loc[-1] + 1} items"
    elif kind == "missing":
        got = "nothing"
    elif kind == "extra_forbidden":
        known = _known_keys(model, loc[:-1]) if model is not None else []
        got, what = f"unknown key {loc[-1]!r}", f"one of {', '.join(known)}" if known else "a known key"
    key = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in (prefix, *loc) if p != "").lstrip(".")
    return ": ".join(s for s in (where, key, f"expected {what}, got {got}") if s)


def _expected(kind: str, ctx: dict[str, Any], msg: str) -> str:
    """What an error of pydantic type `kind` says was expected."""
    if kind == "bad_value":
        return msg
    if kind == "value_error":
        return str(ctx["error"])
    if kind == "literal_error":
        return ctx["expected"]
    if kind == "too_long":
        return f"a list of at most {ctx['max_length']} items"
    if kind in ("too_short", "string_too_short"):
        thing, unit = ("string", "characters") if kind == "string_too_short" else ("list", "items")
        return f"a non-empty {thing}" if ctx["min_length"] == 1 else f"a {thing} of at least {ctx['min_length']} {unit}"
    bound = next((b for b in _BOUNDS if b in ctx), None)
    if bound is not None:
        return f"a value {_BOUNDS[bound]} {ctx[bound]}"
    return _WHAT.get(kind) or msg.removeprefix("Input should be ")


def _known_keys(model: type[BaseModel], loc: tuple[str | int, ...]) -> list[str]:
    """The keys of the (nested) model at `loc` of `model`, or [] when `loc` leads elsewhere."""
    node: Any = model
    for part in loc:
        if isinstance(part, int):
            continue  # an item of a list: the list's annotation already named the item's model
        fields = node.model_fields if _is_model(node) else {}
        if part not in fields:
            return []
        node = _model_in(fields[part].annotation)
    return sorted(node.model_fields) if _is_model(node) else []


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The first model class inside an annotation (`Joint`, `list[Joint]`, `Gripper | None`)."""
    if _is_model(annotation):
        return annotation
    return next((m for m in map(_model_in, get_args(annotation)) if m is not None), None)


def _is_model(obj: Any) -> bool:
    try:
        return issubclass(obj, BaseModel)
    except TypeError:  # not a class (an int, a generic alias such as list[Joint])
        return False
