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
EXACT_SAMPLES = 10_000
"""A system's durations are kept one by one up to this many (exact percentiles); beyond, in `Durations`' histogram."""
HISTOGRAM_RATIO = 1.005
"""Width of a histogram bin, as the ratio of its edges (a percentile from it is within 0.25 %)."""
HISTOGRAM_RANGE_S = (1e-7, 1e3)
"""Durations the histogram resolves, s (shorter and longer ones fall into its end bins)."""
_BINS = int(np.ceil(np.log(HISTOGRAM_RANGE_S[1] / HISTOGRAM_RANGE_S[0]) / np.log(HISTOGRAM_RATIO)))


class Durations:
    """One system's callback durations in bounded memory: a run of hours must not grow the process.

    The first `EXACT_SAMPLES` are kept as they are (percentiles exact, as before); then they are
    folded into a histogram of log-spaced bins (`HISTOGRAM_RATIO` wide) and every later duration only
    counts in its bin. The count and the total stay exact.
    """

    def __init__(self) -> None:
        self.count = 0
        self.total_s = 0.0
        self._exact: list[float] | None = []
        self._histogram = np.zeros(0, dtype=np.int64)

    @staticmethod
    def _bin(seconds: float | np.ndarray) -> np.ndarray:
        x = np.maximum(np.asarray(seconds, dtype=np.float64), HISTOGRAM_RANGE_S[0])
        return np.clip((np.log(x / HISTOGRAM_RANGE_S[0]) / np.log(HISTOGRAM_RATIO)).astype(np.int64), 0, _BINS - 1)

    def add(self, seconds: float) -> None:
        """Count one duration, s."""
        self.count += 1
        self.total_s += seconds
        if self._exact is not None:
            self._exact.append(seconds)
            if len(self._exact) > EXACT_SAMPLES:
                self._histogram = np.bincount(self._bin(np.array(self._exact)), minlength=_BINS).astype(np.int64)
                self._exact = None
        else:
            self._histogram[int(self._bin(seconds))] += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile, s: exact while every duration is kept, else the geometric middle of its bin."""
        if self._exact is not None:
            return float(np.percentile(self._exact, q)) if self._exact else 0.0
        k = int(np.searchsorted(np.cumsum(self._histogram), q / 100.0 * self.count))
        return float(HISTOGRAM_RANGE_S[0] * HISTOGRAM_RATIO ** (min(k, _BINS - 1) + 0.5))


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
        self.samples: dict[str, Durations] = {}
        self.trace_until_s = trace_until_s
        self.calls: list[CallbackCall] = []

    def add(self, name: str, seconds: float) -> None:
        """Record one callback of system ``name``."""
        durations = self.samples.get(name)
        if durations is None:
            durations = self.samples[name] = Durations()
        durations.add(seconds)

    def record(self, name: str, callback: str, time_s: float) -> None:
        """Trace one call of ``callback`` of system ``name`` at simulated time ``time_s`` (if within `trace_until_s`)."""
        if self.trace_until_s is not None and time_s <= self.trace_until_s + TRACE_TOLERANCE_S:
            self.calls.append(CallbackCall(time_s, name, callback))

    def summary(self) -> dict[str, dict[str, float]]:
        """Per system: calls, mean and p95 duration (ms), total (s)."""
        out = {}
        for name, d in sorted(self.samples.items()):
            out[name] = {
                "calls": d.count,
                "mean_ms": round(d.total_s / d.count * 1e3, 4),
                "p95_ms": round(d.percentile(95) * 1e3, 4),
                "total_s": round(d.total_s, 4),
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
