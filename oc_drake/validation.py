"""Field checks shared by the parsers of user input (scene YAML, plan JSON).

Each check takes the value, its field path (``objects[1].size``, ``subgoals[0].target``) and
the parser's error class, called as ``error(path, reason)``: the scene parser passes
`InvalidSceneError`, the plan parser `InvalidTaskError`. A reason names the value with `show`,
a short bounded repr, so that a huge or self-referential value still gives one short line.
"""

from __future__ import annotations

import math
import numbers
import os
import reprlib
import stat
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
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
SHOW_MAX_CHARACTERS = 72
"""`show` cuts a repr longer than this (keeping its start and ``...``)."""
MAX_INPUT_BYTES = 1_000_000
"""A scene file or a plan file may hold at most this many bytes (1 MB); a larger one is refused unread."""


def show(value: Any) -> str:
    """A short, bounded repr of ``value`` for an error message (never raises, never recurses deeply).

    At most `SHOW_MAX_CHARACTERS` characters: nested containers are cut by `reprlib` (a few
    entries, three levels), and what is still longer is cut to its start and ``...``.
    """
    try:
        text = _REPR.repr(value)
    except Exception:  # a repr that fails (an int beyond str's digit limit, a hostile __repr__)
        return f"a {type(value).__name__}"
    return text if len(text) <= SHOW_MAX_CHARACTERS else text[: SHOW_MAX_CHARACTERS - 3] + "..."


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


def read_text_file(path: str | Path, where: str, error: ErrorType, *, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of a user's input file, refused before reading when it is not a small regular file.

    Args:
        path: the file.
        where: the field path errors name (``scene``, ``plan``).
        error: the parser's error class.
        max_bytes: the largest file accepted (`MAX_INPUT_BYTES` by default).

    Returns:
        The text.

    Raises:
        OcDrakeError: (as ``error(where, reason)``) when the path cannot be read (missing, no
            permission, a NUL character in it), is a folder, a pipe or a device (which could
            block or never end), holds more than ``max_bytes`` bytes, or is not UTF-8. Every
            reason starts ``cannot read '<path>'`` or names the path.
    """
    shown = repr(str(path))
    try:
        info = os.stat(path)
    except OSError as e:
        raise error(where, f"cannot read {shown}: {e.strerror or e}") from None
    except ValueError:  # an embedded NUL character
        raise error(where, f"cannot read {shown}: the path holds a NUL character") from None
    if stat.S_ISDIR(info.st_mode):
        raise error(where, f"cannot read {shown}: it is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise error(where, f"cannot read {shown}: not a regular file (a pipe, a socket or a device)")
    too_big = f"{shown} holds more than {max_bytes} bytes, the most an input file may hold"
    if info.st_size > max_bytes:
        raise error(where, too_big)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise error(where, f"cannot read {shown}: {e.strerror or e}") from None
    if len(data) > max_bytes:  # it grew since the stat
        raise error(where, too_big)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(where, f"{shown} is not UTF-8 text (byte {e.start})") from None


def bounded_data(value: Any, where: str, error: ErrorType, *, max_values: int, max_depth: int, subject: str = "the data") -> None:
    """Refuse decoded data (YAML, JSON) that expands to too many values, nests too deeply or contains itself.

    A YAML alias shares one object between several places, so ten lines can stand for a tree of
    ten to the ninth values (the "billion laughs"): walking it naively never ends. This walk
    counts each shared object's expanded size once (memoized by identity), so it runs in time
    linear in the number of distinct objects, however large the expansion.

    Args:
        value: the decoded data (dicts, lists, scalars).
        where: the field path errors name.
        error: the parser's error class.
        max_values: the most values (containers and scalars, counted as expanded) accepted.
        max_depth: the deepest nesting accepted (a scalar at the top is depth 0).
        subject: how the reason names the data (a file's path, quoted).

    Raises:
        OcDrakeError: (as ``error(where, reason)``) over either bound, or for a container that
            contains itself (an alias inside its own anchor).
    """
    too_many = f"{subject} expands to more than {max_values} values (YAML aliases repeat their anchors)"
    too_deep = f"{subject} nests deeper than {max_depth} levels"
    if not _is_container(value):
        return
    if max_values < 1:
        raise error(where, too_many)
    if max_depth < 1:
        raise error(where, too_deep)
    finished: dict[int, tuple[int, int]] = {}  # id -> (expanded values, depth) of each container walked
    keep: list[Any] = [value]  # every container walked stays alive, so that no id is reused during the walk
    stack = [_Frame(value, 0)]
    while stack:
        frame = stack[-1]
        if frame.next == len(frame.children):
            stack.pop()
            finished[id(frame.node)] = (frame.values, frame.depth)
            if stack:
                stack[-1].add(frame.values, frame.depth)
                if stack[-1].values > max_values:
                    raise error(where, too_many)
            continue
        kid = frame.children[frame.next]
        frame.next += 1
        if not _is_container(kid):
            frame.add(1, 0)
        elif id(kid) in finished:
            frame.add(*finished[id(kid)])
        elif any(f.node is kid for f in stack):
            raise error(where, f"{subject} contains itself (a YAML alias inside its own anchor)")
        else:
            keep.append(kid)
            stack.append(_Frame(kid, frame.level + 1))
        if frame.values > max_values:
            raise error(where, too_many)
        if stack[-1].level + stack[-1].depth > max_depth or frame.level + frame.depth > max_depth:
            raise error(where, too_deep)


def _is_container(node: Any) -> bool:
    return isinstance(node, (Mapping, list, tuple))


class _Frame:
    """A container being walked by `bounded_data`: its children, the next one, and the totals so far.

    ``level`` is its nesting level (the top container 0); ``values`` counts it and its expanded
    contents walked so far; ``depth`` is the depth of that part (1 for a container of scalars).
    """

    def __init__(self, node: Any, level: int) -> None:
        self.node = node
        self.level = level
        self.children = [v for pair in node.items() for v in pair] if isinstance(node, Mapping) else list(node)
        self.next = 0
        self.values = 1
        self.depth = 1

    def add(self, values: int, depth: int) -> None:
        self.values += values
        self.depth = max(self.depth, depth + 1)
