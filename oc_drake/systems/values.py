"""Payloads of the diagram's abstract ports, checked in one place."""

from __future__ import annotations

from typing import Any, TypeVar

from pydrake.common.value import AbstractValue

from oc_drake.plan import Plan
from oc_drake.state import RobotSnapshot

T = TypeVar("T")


def expect(value: Any, kind: type[T], port: str) -> T:
    """``value`` if it is a ``kind``; else a `TypeError` naming the port, the expected and the actual type."""
    if not isinstance(value, kind):
        raise TypeError(f"input port '{port}': expected a {kind.__name__}, got {type(value).__name__}")
    return value


def plan_model_value() -> AbstractValue:
    """The model value of a plan port (a `Plan`; ``None`` until one is connected and evaluated)."""
    return AbstractValue.Make(None)


def snapshot_model_value() -> AbstractValue:
    """The model value of a robot port (a `RobotSnapshot`)."""
    return AbstractValue.Make(None)


__all__ = ["Plan", "RobotSnapshot", "expect", "plan_model_value", "snapshot_model_value"]
