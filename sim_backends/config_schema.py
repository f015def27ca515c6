"""The schema layer of sim_backends' files (the work cell): strict pydantic models, errors as one line.

A reduced twin of drivers/config_schema.py, which sim_backends/ may not import (imports point
downward: hil/ uses drivers/ and sim_backends/, which do not use each other). Same base model,
same `bad_value` convention, same line `<where>: <dotted.key>: expected <what>, got <value!r>`;
only the list of known keys after an unknown one is left out.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Strict, ValidationError
from pydantic_core import PydanticCustomError

Pair = Annotated[tuple[float, float], Strict(False)]
"""Two numbers, written as a TOML array."""


class Schema(BaseModel):
    """Base of every model: strict, closed (unknown keys refused), finite numbers, frozen."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)


def bad_value(expected: str, value: Any, *key: str | int) -> PydanticCustomError:
    """The error of a cross-field rule: `key` (relative to the validated model) should be `expected`, is `value`."""
    return PydanticCustomError("bad_value", "{expected}", {"expected": expected, "key": key, "value": value})


_WHAT = {"int_type": "an integer", "float_type": "a number", "string_type": "a string", "list_type": "a list",
         "tuple_type": "a list", "model_type": "a table", "finite_number": "a finite number",
         "missing": "a value (the key is required)", "extra_forbidden": "a known key"}
_BOUNDS = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}


def error_line(exc: ValidationError, where: str) -> str:
    """The first error of `exc` as one line: `<where>: <dotted.key>: expected <what>, got <value!r>`."""
    err = exc.errors(include_url=False)[0]
    kind, loc, ctx = err["type"], tuple(err["loc"]), err.get("ctx") or {}
    got, what = repr(err["input"]), _WHAT.get(kind) or err["msg"].removeprefix("Input should be ")
    bound = next((b for b in _BOUNDS if b in ctx), None)
    if kind == "bad_value":
        loc, got = loc + tuple(ctx["key"]), repr(ctx["value"])
    elif kind == "missing" and loc and isinstance(loc[-1], int):  # a fixed-length array one item short
        loc, what = loc[:-1], f"a list of at least {loc[-1] + 1} items"
    elif kind == "missing":
        got = "nothing"
    elif kind == "extra_forbidden":
        got = f"unknown key {loc[-1]!r}"
    elif kind in ("value_error", "literal_error"):
        what = str(ctx["error"]) if kind == "value_error" else ctx["expected"]
    elif kind in ("too_short", "too_long"):
        what = f"a list of at least {ctx['min_length']} items" if kind == "too_short" \
            else f"a list of at most {ctx['max_length']} items"
    elif bound is not None:
        what = f"a value {_BOUNDS[bound]} {ctx[bound]}"
    key = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".")
    return ": ".join(s for s in (where, key, f"expected {what}, got {got}") if s)
