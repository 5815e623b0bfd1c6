"""Field checks shared by the parsers of user input (scene YAML, plan JSON).

Each check takes the value, its field path (``objects[1].size``, ``subgoals[0].target``) and
the parser's error class, called as ``error(path, reason)``: the scene parser passes
`InvalidSceneError`, the plan parser `InvalidTaskError`. A reason names the value with `show`,
a short bounded repr, so that a huge or self-referential value still gives one short line.
"""

from __future__ import annotations

import math
import numbers
import reprlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from oc_drake.errors import OcDrakeError

ErrorType = Callable[[str, str], OcDrakeError]
"""A parser's error class: ``error(path, reason)``."""

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = 60
_REPR.maxother = 60

NAME_CHARACTERS = "letters, digits, '_' or '-'"
"""What a `name` may hold, as a message says it."""


def show(value: Any) -> str:
    """A short, bounded repr of ``value`` for an error message (never raises, never recurses deeply)."""
    try:
        return _REPR.repr(value)
    except Exception:  # a repr that fails (an int beyond str's digit limit, a hostile __repr__)
        return f"a {type(value).__name__}"


def child(where: str, key: Any) -> str:
    """The path of ``key`` under ``where``: ``where.key``, or ``where['odd key']`` for a key that is no identifier."""
    if isinstance(key, str) and key.isidentifier() and key.isascii():
        return f"{where}.{key}" if where else key
    return f"{where}[{show(key)}]"


def number(value: Any, where: str, error: ErrorType, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a finite float (a real number, not a bool), positive or non-negative if asked."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise error(where, f"expected a number, got {show(value)}")
    try:
        v = float(value)
    except (ArithmeticError, TypeError, ValueError):  # an int too large for a float
        raise error(where, f"must be finite, got {show(value)}") from None
    if not math.isfinite(v):
        raise error(where, f"must be finite, got {show(value)}")
    if positive and v <= 0:
        raise error(where, f"must be positive, got {show(value)}")
    if nonnegative and v < 0:
        raise error(where, f"must be non-negative, got {show(value)}")
    return v


def vector(
    value: Any,
    where: str,
    length: int,
    error: ErrorType,
    *,
    what: str | None = None,
    positive: bool = False,
    nonnegative: bool = False,
) -> tuple[float, ...]:
    """``value`` as a list or tuple of ``length`` `number` s; entry ``i`` is checked at ``where[i]``.

    Args:
        value: the raw value.
        where: its field path.
        length: the number of entries (2 or 3 for a point, 4 for a quaternion or a color).
        error: the parser's error class.
        what: how the message names the expected value (default ``a list of <length> numbers``).
        positive: every entry must be > 0.
        nonnegative: every entry must be >= 0.

    Returns:
        The entries as floats.
    """
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise error(where, f"expected {what or f'a list of {length} numbers'}, got {show(value)}")
    return tuple(number(v, f"{where}[{i}]", error, positive=positive, nonnegative=nonnegative) for i, v in enumerate(value))


def mapping(
    value: Any,
    where: str,
    allowed: Iterable[str] | None,
    error: ErrorType,
    *,
    what: str = "a mapping",
    prefix: str | None = None,
    optional: bool = False,
) -> Mapping[Any, Any]:
    """``value`` as a mapping whose keys are all strings in ``allowed``.

    Args:
        value: the raw value.
        where: its field path.
        allowed: the known keys, or ``None`` for any key.
        error: the parser's error class.
        what: how the message names the expected value.
        prefix: the path the keys are children of (``where`` by default; ``""`` for the top level).
        optional: ``None`` reads as an empty mapping.

    Returns:
        ``value`` itself.
    """
    if value is None and optional:
        return {}
    if not isinstance(value, Mapping):
        raise error(where, f"expected {what}, got {show(value)}")
    if allowed is not None:
        known = tuple(allowed)
        for key in value:
            if not isinstance(key, str) or key not in known:
                raise error(
                    child(where if prefix is None else prefix, key), f"unknown field {show(key)} (allowed: {', '.join(known)})"
                )
    return value


def sequence(value: Any, where: str, error: ErrorType, *, what: str = "a list") -> list[Any] | tuple[Any, ...]:
    """``value`` if it is a list or a tuple."""
    if not isinstance(value, (list, tuple)):
        raise error(where, f"expected {what}, got {show(value)}")
    return value


def required(d: Mapping[Any, Any], key: str, where: str, error: ErrorType) -> Any:
    """``d[key]``; ``error(where.key, "missing")`` without it."""
    if key not in d:
        raise error(child(where, key), "missing")
    return d[key]


def string(value: Any, where: str, error: ErrorType, *, optional: bool = False) -> str | None:
    """``value`` if it is a string (or ``None`` when ``optional``)."""
    if value is None and optional:
        return None
    if not isinstance(value, str):
        raise error(where, f"expected a string, got {show(value)}")
    return value


def name(value: Any, where: str, error: ErrorType) -> str:
    """``value`` if it is a non-empty string of `NAME_CHARACTERS`."""
    if not isinstance(value, str) or not value or not all(c.isalnum() or c in "_-" for c in value):
        raise error(where, f"expected a name of {NAME_CHARACTERS}, got {show(value)}")
    return value


def choice(value: Any, where: str, choices: tuple[str, ...], what: str, error: ErrorType) -> str:
    """``value`` if it is one of ``choices``; else ``unknown <what> <value> (known: ...)``."""
    if not isinstance(value, str) or value not in choices:
        raise error(where, f"unknown {what} {show(value)} (known: {', '.join(choices)})")
    return value
