"""Wall time spent in each system's callbacks, for the run summary's timing table, and when each ran.

Callbacks decorated with `timed_callback` record their duration into the timer made active by
`timing()` (none by default: then they cost one global lookup). The timer is a diagnostic of one
process, not part of any system's state, so it does not break context cloning or resets.

``timing(trace_until_s=T)`` also records every call up to simulated time ``T`` as a `CallbackCall`
(the context's time, the system, the callback), in the order the simulator ran them: the schedule
of the diagram's events as executed (the plant's own step is not one of these callbacks).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from oc_drake.errors import UsageError

F = TypeVar("F", bound=Callable[..., Any])

TRACE_TOLERANCE_S = 1e-9
"""A call at most this much after ``trace_until_s`` is still traced (event times are sums of floats), s."""


@dataclass(frozen=True)
class CallbackCall:
    """One traced callback.

    Attributes:
        time_s: the simulated time of the context it ran on, s.
        system: the system's name.
        callback: the method's name (``_Update``, ``_UpdateServo``, ``_Publish``, ...).
    """

    time_s: float
    system: str
    callback: str


class CallbackTimer:
    """Durations of system callbacks by system name, and optionally the calls themselves up to a simulated time.

    Args:
        trace_until_s: record every call up to this simulated time in `calls` (s, finite, at least 0);
            ``None`` records none.

    Raises:
        UsageError: naming ``trace_until_s`` when it is negative or not finite.
    """

    def __init__(self, *, trace_until_s: float | None = None) -> None:
        if trace_until_s is not None and not (math.isfinite(trace_until_s) and trace_until_s >= 0.0):
            raise UsageError("trace_until_s", f"must be a finite time of at least 0 s, got {trace_until_s!r}")
        self.samples: dict[str, list[float]] = {}
        self.trace_until_s = trace_until_s
        self.calls: list[CallbackCall] = []

    def add(self, name: str, seconds: float) -> None:
        """Record one callback of system ``name``."""
        self.samples.setdefault(name, []).append(seconds)

    def record(self, name: str, callback: str, time_s: float) -> None:
        """Trace one call of ``callback`` of system ``name`` at simulated time ``time_s`` (if within `trace_until_s`)."""
        if self.trace_until_s is not None and time_s <= self.trace_until_s + TRACE_TOLERANCE_S:
            self.calls.append(CallbackCall(time_s, name, callback))

    def summary(self) -> dict[str, dict[str, float]]:
        """Per system: calls, mean and p95 duration (ms), total (s)."""
        out = {}
        for name, values in sorted(self.samples.items()):
            ms = np.array(values) * 1e3
            out[name] = {
                "calls": int(len(ms)),
                "mean_ms": round(float(ms.mean()), 4),
                "p95_ms": round(float(np.percentile(ms, 95)), 4),
                "total_s": round(float(ms.sum() / 1e3), 4),
            }
        return out

    def table(self, wall_time_s: float) -> str:
        """The summary as a printable table, with each system's share of ``wall_time_s``."""
        rows = [f"{'system':<24} {'calls':>7} {'mean ms':>9} {'p95 ms':>9} {'share':>7}"]
        for name, s in self.summary().items():
            share = s["total_s"] / wall_time_s if wall_time_s > 0 else 0.0
            rows.append(f"{name:<24} {s['calls']:>7d} {s['mean_ms']:>9.3f} {s['p95_ms']:>9.3f} {share:>6.1%}")
        return "\n".join(rows)


_ACTIVE: CallbackTimer | None = None


@contextmanager
def timing(*, trace_until_s: float | None = None) -> Iterator[CallbackTimer]:
    """Make a new timer active for the ``with`` block and give it to the caller.

    Args:
        trace_until_s: also record each call up to this simulated time (`CallbackTimer.calls`), s.
    """
    global _ACTIVE
    previous, _ACTIVE = _ACTIVE, CallbackTimer(trace_until_s=trace_until_s)
    try:
        yield _ACTIVE
    finally:
        _ACTIVE = previous


def timed_callback(fn: F) -> F:
    """Decorate a LeafSystem callback so its duration is recorded under the system's name."""

    @functools.wraps(fn)
    def wrapper(self: Any, *args: Any) -> Any:
        timer = _ACTIVE
        if timer is None:
            return fn(self, *args)
        if timer.trace_until_s is not None and args:
            timer.record(self.get_name(), fn.__name__, float(args[0].get_time()))  # args[0]: the callback's context
        start = time.perf_counter()
        try:
            return fn(self, *args)
        finally:
            timer.add(self.get_name(), time.perf_counter() - start)

    return wrapper  # type: ignore[return-value]
