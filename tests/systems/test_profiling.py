"""oc_drake.systems.profiling: callback durations per system, and the traced schedule of the calls."""

from __future__ import annotations

import math

import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from oc_drake.errors import UsageError
from oc_drake.systems.profiling import CallbackCall, CallbackTimer, timed_callback, timing


class _Ticker(LeafSystem):
    """A discrete update at ``period_s`` and a publish at twice that period, both timed."""

    def __init__(self, name: str, period_s: float) -> None:
        super().__init__()
        self.set_name(name)
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._Update)
        self.DeclarePeriodicPublishEvent(2 * period_s, 0.0, self._Publish)

    @timed_callback
    def _Update(self, context, discrete_state) -> EventStatus:
        discrete_state.get_mutable_vector().SetAtIndex(0, context.get_discrete_state_vector().GetAtIndex(0) + 1.0)
        return EventStatus.Succeeded()

    @timed_callback
    def _Publish(self, context) -> EventStatus:
        return EventStatus.Succeeded()


def _simulate(until_s: float, **timing_args):
    builder = DiagramBuilder()
    builder.AddSystem(_Ticker("fast", 0.005))
    builder.AddSystem(_Ticker("slow", 0.02))
    simulator = Simulator(builder.Build())
    with timing(**timing_args) as timer:
        simulator.AdvanceTo(until_s)
    return timer


def _times(timer: CallbackTimer, system: str, callback: str) -> list[float]:
    return [c.time_s for c in timer.calls if c.system == system and c.callback == callback]


def test_the_trace_holds_each_call_at_its_event_time_up_to_the_limit():
    timer = _simulate(0.1, trace_until_s=0.04)
    # Hand-computed: updates every period from 0, publishes every two periods, nothing after 0.04 s.
    assert _times(timer, "fast", "_Update") == pytest.approx([0.005 * k for k in range(9)], abs=1e-12)
    assert _times(timer, "fast", "_Publish") == pytest.approx([0.01 * k for k in range(5)], abs=1e-12)
    assert _times(timer, "slow", "_Update") == pytest.approx([0.0, 0.02, 0.04], abs=1e-12)
    assert _times(timer, "slow", "_Publish") == pytest.approx([0.0, 0.04], abs=1e-12)
    assert len(timer.calls) == 9 + 5 + 3 + 2
    assert all(isinstance(c, CallbackCall) for c in timer.calls)


def test_the_trace_is_in_the_order_the_simulator_ran_the_calls():
    timer = _simulate(0.03, trace_until_s=0.02)
    times = [c.time_s for c in timer.calls]
    assert times == sorted(times)
    # Drake publishes at the end of the step that reaches a time, then starts the next step with that time's
    # updates: at each event time the publishes come first (they see the state before the tick's updates).
    at_zero = [(c.system, c.callback) for c in timer.calls if c.time_s == 0.0]
    assert at_zero == [("fast", "_Publish"), ("slow", "_Publish"), ("fast", "_Update"), ("slow", "_Update")]
    at_20ms = [(c.system, c.callback) for c in timer.calls if abs(c.time_s - 0.02) < 1e-12]
    assert at_20ms == [("fast", "_Publish"), ("fast", "_Update"), ("slow", "_Update")]  # "slow" publishes every 40 ms


def test_durations_count_every_call_and_the_trace_is_off_by_default():
    timer = _simulate(0.1)
    assert timer.calls == []
    summary = timer.summary()
    # AdvanceTo(0.1) ends with the publishes at 0.1 s, before the updates at 0.1 s: "fast" updates at 0, 5 ms, ...,
    # 95 ms (20) and publishes every 10 ms from 0 to 0.1 s (11); "slow" updates 5 times and publishes 3 times.
    assert summary["fast"]["calls"] == 20 + 11
    assert summary["slow"]["calls"] == 5 + 3
    assert all(s["mean_ms"] >= 0.0 for s in summary.values())


def test_a_callback_outside_a_timing_block_records_nothing():
    with timing() as timer:
        pass
    builder = DiagramBuilder()
    builder.AddSystem(_Ticker("fast", 0.005))
    Simulator(builder.Build()).AdvanceTo(0.01)
    assert timer.samples == {} and timer.calls == []


@pytest.mark.parametrize("bad", [-0.01, math.inf, math.nan])
def test_a_trace_limit_that_is_not_a_finite_time_is_refused(bad):
    with pytest.raises(UsageError) as info:
        CallbackTimer(trace_until_s=bad)
    assert info.value.flag == "trace_until_s" and repr(bad) in str(info.value)


def test_durations_stay_exact_then_fold_into_a_bounded_histogram():
    import numpy as np

    from oc_drake.systems.profiling import EXACT_SAMPLES, Durations

    rng = np.random.default_rng(3)
    x = rng.lognormal(-8.0, 0.7, 3 * EXACT_SAMPLES)
    d = Durations()
    for v in x[:EXACT_SAMPLES]:
        d.add(float(v))
    assert d.percentile(95) == np.percentile(x[:EXACT_SAMPLES], 95)  # exact while kept
    for v in x[EXACT_SAMPLES:]:
        d.add(float(v))
    assert d._exact is None and d._histogram.nbytes < 100_000  # a long run's memory does not grow with its calls
    assert d.count == len(x) and d.total_s == pytest.approx(x.sum(), rel=1e-12)
    for q in (50, 95, 99):
        assert d.percentile(q) == pytest.approx(np.percentile(x, q), rel=0.005)
