"""Wall time spent in each system's callbacks, for the run summary's timing table.

Callbacks decorated with `timed_callback` record their duration into the timer made active by
`timing()` (none by default: then they cost one global lookup). The timer is a diagnostic of one
process, not part of any system's state, so it does not break context cloning or resets.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])


class CallbackTimer:
    """Durations of system callbacks by system name."""

    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = {}

    def add(self, name: str, seconds: float) -> None:
        """Record one callback of system ``name``."""
        self.samples.setdefault(name, []).append(seconds)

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
def timing() -> Iterator[CallbackTimer]:
    """Make a new timer active for the ``with`` block and give it to the caller."""
    global _ACTIVE
    previous, _ACTIVE = _ACTIVE, CallbackTimer()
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
        start = time.perf_counter()
        try:
            return fn(self, *args)
        finally:
            timer.add(self.get_name(), time.perf_counter() - start)

    return wrapper  # type: ignore[return-value]
